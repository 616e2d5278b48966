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
from calib.geometry import N_LEGS, Design
from calib.kinematics import cross3, inverse_jacobian, vector_norms
from calib.rotations import rotvec_to_matrix

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Leg lengths are ~1 m, so 1e-13 m is a few hundred ulps: reachable, and far below
# anything a tracker sees.
DEFAULT_TOLERANCE = 1e-13  # [m]
# Beyond this condition number of J_x (rotations scaled by the platform size, see
# `condition_numbers`) a 1e-13 m leg residual no longer pins the pose to better than
# ~1e-5 m: the pose is reported as near-singular.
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


def _rotation_scale(design: Design) -> float:
    """A length [m] turning the rotation columns of J_x into lengths: the platform's size.

    With it the condition number is the same for a 50 mm and a 3 m machine of one shape.
    """
    a = design.platform_joints
    return float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1)))) or 1.0


def condition_numbers(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """1-norm condition numbers (n,) of J_x with rotations scaled by the platform size.

    The 1-norm condition number is within a factor 6 of the 2-norm one and costs an LU
    inverse instead of an SVD; singular or non-finite Jacobians give inf.
    """
    return _condition(design, inverse_jacobian(design, p, R))


def _condition(design: Design, J: Array) -> Array:
    """`condition_numbers` of given inverse Jacobians (n, 6, 6) (scaled in place)."""
    J[..., 3:] /= _rotation_scale(design)
    out: Array = np.full(J.shape[0], np.inf)
    finite = np.all(np.isfinite(J), axis=(1, 2))
    if np.any(finite):
        Jf: Array = J[finite]
        inv: Array
        try:
            inv = np.asarray(np.linalg.inv(Jf), dtype=np.float64)
        except np.linalg.LinAlgError:
            inv = np.full_like(Jf, np.inf)
            ok = np.abs(np.linalg.det(Jf)) > 0
            inv[ok] = np.linalg.inv(Jf[ok])
        out[finite] = _norm_1(Jf) * _norm_1(inv)
    out[np.isnan(out)] = np.inf
    return out


def _norm_1(M: Array) -> Array:
    """Matrix 1-norms (n,) of (n, k, k): the largest absolute column sum."""
    out: Array = np.abs(M).sum(axis=1).max(axis=1)
    return out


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

    Starts from p0 (n, 3) or (3,), R0 (n, 3, 3) or (3, 3); by default from the home pose
    (all legs at mid-stroke), from which Newton converges for poses inside the workspace.
    A pose whose step is not finite (singular J_x) stops and is reported unconverged.
    """
    q_arr = np.atleast_2d(np.asarray(q, dtype=float))
    if q_arr.ndim != 2 or q_arr.shape[1] != N_LEGS:
        raise ValueError(f"q: expected shape (n, {N_LEGS}), got {q_arr.shape}")
    n = q_arr.shape[0]
    target = q_arr + design.leg_offsets[None, :]
    shared_start = p0 is None and R0 is None
    if p0 is None or R0 is None:
        guess_p, guess_R = _home_or_guess(design)
    p = np.array(np.broadcast_to(guess_p if p0 is None else p0, (n, 3)), dtype=float)
    R = np.array(np.broadcast_to(guess_R if R0 is None else R0, (n, 3, 3)), dtype=float)
    iterations = np.zeros(n, dtype=np.int64)
    a, b = design.platform_joints, design.base_joints
    Ra = a @ np.swapaxes(R, -1, -2)
    legs = p[:, None, :] + Ra - b
    lengths = vector_norms(legs)
    err = target - lengths
    active = np.max(np.abs(err), axis=1) > tol
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        # Work on the still-active poses only; skip the gather while all are active.
        sel: slice | NDArray[np.intp] = slice(None) if idx.size == n else idx
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            if shared_start and iterations[idx[0]] == 0:
                # All poses start at one pose, so the first Newton step shares one J_x.
                J0 = inverse_jacobian(design, p[:1], R[:1])
                step = err[sel] @ _solve(J0, np.eye(N_LEGS)[None])[0].T
            else:
                u = legs[sel] / lengths[sel][..., None]
                J = np.concatenate([u, cross3(Ra[sel], u)], axis=-1)
                step = _solve(J, err[sel])
            p_s = p[sel] + step[:, :3]
            R_s = rotvec_to_matrix(step[:, 3:]) @ R[sel]
            Ra_s = a @ np.swapaxes(R_s, -1, -2)
            legs_s = p_s[:, None, :] + Ra_s - b
            lengths_s = vector_norms(legs_s)
        err_s = target[sel] - lengths_s
        if idx.size == n:
            p, R, Ra, legs, lengths, err = p_s, R_s, Ra_s, legs_s, lengths_s, err_s
        else:
            p[sel], R[sel], Ra[sel], legs[sel], lengths[sel] = p_s, R_s, Ra_s, legs_s, lengths_s
            err[sel] = err_s
        iterations[sel] += 1
        with np.errstate(invalid="ignore"):
            active[sel] = np.all(np.isfinite(err_s), axis=1) & (np.max(np.abs(err_s), axis=1) > tol)
    leg_error = np.max(np.abs(err), axis=1)
    converged = np.isfinite(leg_error) & (leg_error <= tol)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # J_x at the final poses from the leg vectors already at hand.
        u = legs / lengths[..., None]
        cond = _condition(design, np.concatenate([u, cross3(Ra, u)], axis=-1))
    singular = cond > SINGULAR_CONDITION
    return FKResult(p, R, converged, singular, iterations, np.nan_to_num(leg_error, nan=np.inf))


def _solve(J: Array, rhs: Array) -> Array:
    """Batched solve (m, 6, 6) x = (m, 6) or (m, 6, k); a singular J gives NaN for its pose."""
    vector = rhs.ndim == 2
    b = rhs[..., None] if vector else rhs
    try:
        out: Array = np.asarray(np.linalg.solve(J, b), dtype=np.float64)
    except np.linalg.LinAlgError:
        ok = np.all(np.isfinite(J), axis=(1, 2))
        ok[ok] = np.abs(np.linalg.det(J[ok])) > 0
        out = np.full(np.broadcast_shapes(b.shape, (J.shape[0], 1, 1)), np.nan)
        if np.any(ok):
            out[ok] = np.linalg.solve(J[ok], b[ok])
    return out[..., 0] if vector else out


def _home_or_guess(design: Design) -> tuple[Array, Array]:
    """The home pose when forward kinematics reaches it from the guess, else the guess."""
    guess_p, guess_R = initial_guess(design)
    q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
    home = forward_kinematics(design, np.full((1, N_LEGS), q_mid), guess_p, guess_R)
    if bool(home.ok[0]):
        return home.positions[0], home.rotations[0]
    return guess_p, guess_R


def home_pose(design: Design) -> tuple[Array, Array]:
    """The home pose (3,), (3, 3): all legs at mid-stroke (q = 0 when there is no stroke)."""
    q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
    guess_p, guess_R = initial_guess(design)
    result = forward_kinematics(design, np.full((1, N_LEGS), q_mid), guess_p, guess_R)
    result.raise_on_failure()
    return result.positions[0], result.rotations[0]
