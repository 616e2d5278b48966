"""Forward kinematics: drive displacements -> platform pose, by batched Newton iteration.

There is no closed form; Newton on the six leg equations `|p + R a_i - b_i| = L0_i + q_i`
with the inverse Jacobian J_x, the pose updated by `p += dp`, `R <- exp(dphi) R`.
Each pose reports whether it converged and whether J_x was near-singular there, so a
wrong pose is never returned silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import ConvergenceError, WorkspaceError
from calib.geometry import Design
from calib.kinematics import inverse_jacobian, leg_lengths
from calib.rotations import rotvec_to_matrix

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Leg lengths are ~1 m, so 1e-13 m is a few hundred ulps: reachable, and far below
# anything a tracker sees.
DEFAULT_TOLERANCE = 1e-13  # [m]
# Beyond this condition number of J_x a 1e-13 m leg residual no longer pins the pose
# to better than ~1e-5 m or rad: the pose is reported as near-singular.
SINGULAR_CONDITION = 1e8


@dataclass(frozen=True, eq=False)
class FKResult:
    """Forward kinematics of n poses.

    Attributes:
        positions: (n, 3) [m]. rotations: (n, 3, 3).
        converged: (n,) max leg-length error below tolerance.
        singular: (n,) cond(J_x) above SINGULAR_CONDITION at the solution.
        iterations: (n,) Newton iterations used.
        leg_error: (n,) max |L(pose) - L_target| over the legs [m].
    """

    positions: Array
    rotations: Array
    converged: BoolArray
    singular: BoolArray
    iterations: NDArray[np.int64]
    leg_error: Array

    @property
    def ok(self) -> BoolArray:
        """(n,) converged and not near-singular."""
        out: BoolArray = self.converged & ~self.singular
        return out

    def raise_on_failure(self) -> FKResult:
        """Return self, or raise naming the first poses that failed."""
        bad = np.flatnonzero(~self.ok)
        if bad.size:
            first = ", ".join(str(int(i)) for i in bad[:5])
            if np.any(self.singular[bad]):
                raise WorkspaceError(
                    f"forward kinematics: near-singular Jacobian at pose(s) {first}"
                    f" ({bad.size} of {self.ok.size} poses failed)"
                )
            raise ConvergenceError(
                f"forward kinematics did not converge at pose(s) {first}"
                f" (max leg error {self.leg_error[bad].max():.3g} m;"
                f" {bad.size} of {self.ok.size} poses failed)"
            )
        return self


def initial_guess(design: Design) -> tuple[Array, Array]:
    """A pose (3,), (3, 3) near mid-stroke: centroids aligned, height from the mean leg."""
    q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
    length = float(np.mean(design.leg_offsets)) + q_mid
    offset = design.base_joints.mean(axis=0) - design.platform_joints.mean(axis=0)
    reach = np.linalg.norm(
        design.platform_joints[:, :2] + offset[:2] - design.base_joints[:, :2], axis=1
    )
    height = float(np.sqrt(max(length**2 - float(np.mean(reach**2)), (0.5 * length) ** 2)))
    return offset + np.array([0.0, 0.0, height]), np.eye(3)


def forward_kinematics(
    design: Design,
    q: ArrayLike,
    p0: ArrayLike | None = None,
    R0: ArrayLike | None = None,
    *,
    tol: float = DEFAULT_TOLERANCE,
    max_iter: int = 30,
) -> FKResult:
    """Poses (n, 3), (n, 3, 3) whose legs have displacements q (n, 6) [m].

    Starts from p0 (n, 3) or (3,), R0 (n, 3, 3) or (3, 3); by default from the
    mid-stroke guess, from which Newton converges for poses inside the workspace.
    """
    q_arr = np.atleast_2d(np.asarray(q, dtype=float))
    n = q_arr.shape[0]
    target = q_arr + design.leg_offsets[None, :]
    guess_p, guess_R = initial_guess(design)
    p = np.array(np.broadcast_to(guess_p if p0 is None else p0, (n, 3)), dtype=float)
    R = np.array(np.broadcast_to(guess_R if R0 is None else R0, (n, 3, 3)), dtype=float)
    iterations = np.zeros(n, dtype=np.int64)
    err = target - leg_lengths(design, p, R)
    active = np.max(np.abs(err), axis=1) > tol
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        J = inverse_jacobian(design, p[idx], R[idx])
        try:
            step = np.linalg.solve(J, err[idx][..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.stack(
                [np.linalg.lstsq(Jk, ek, rcond=None)[0] for Jk, ek in zip(J, err[idx], strict=True)]
            )
        p[idx] += step[:, :3]
        R[idx] = rotvec_to_matrix(step[:, 3:]) @ R[idx]
        iterations[idx] += 1
        err[idx] = target[idx] - leg_lengths(design, p[idx], R[idx])
        finite = np.all(np.isfinite(err[idx]), axis=1)
        active[idx] = finite & (np.max(np.abs(err[idx]), axis=1) > tol)
    leg_error = np.max(np.abs(err), axis=1)
    converged = np.isfinite(leg_error) & (leg_error <= tol)
    with np.errstate(invalid="ignore"):
        cond = np.linalg.cond(inverse_jacobian(design, np.nan_to_num(p), np.nan_to_num(R)))
    singular = ~np.isfinite(cond) | (cond > SINGULAR_CONDITION)
    return FKResult(p, R, converged, singular, iterations, np.nan_to_num(leg_error, nan=np.inf))


def home_pose(design: Design) -> tuple[Array, Array]:
    """The home pose (3,), (3, 3): all legs at mid-stroke (q = 0 when there is no stroke)."""
    q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
    result = forward_kinematics(design, np.full((1, 6), q_mid)).raise_on_failure()
    return result.positions[0], result.rotations[0]
