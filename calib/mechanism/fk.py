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
from calib.mechanism import fk_newton as fkn
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.ik import inverse_jacobian

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Leg lengths are ~1 m, so 1e-13 m is a few hundred ulps: reachable, and far below
# anything a tracker sees.
DEFAULT_TOLERANCE = 1e-13  # [m]
# A converged pose is known to |J_x^-1| * leg error ~ cond(J_x) * 1e-13 m (rotations
# scaled by the platform size, see `condition_numbers`). Inside the workspace cond is
# 10..50, so poses come out to ~1e-12 m; above 1e4 they would be off by up to ~1e-9 m
# (the project's noise-free bar), so such a pose is reported near-singular, not returned
# as good. (At 1e8 a platform 1e-9 m above the base plane passed as a pose 1.7e-7 m off.)
SINGULAR_CONDITION = 1e4


@dataclass(frozen=True, eq=False)
class FKResult:
    """Forward kinematics of n poses.

    Attributes:
        positions: (n, 3) [m]. rotations: (n, 3, 3).
        converged: (n,) max leg-length error below tolerance.
        singular: (n,) cond(J_x) above SINGULAR_CONDITION at the returned pose.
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
        """Return self, or raise naming the first poses that failed by their 0-based index
        in the batch (the caller knows which file line or trial a pose came from)."""
        bad = np.flatnonzero(~self.ok)
        if bad.size:
            first = ", ".join(str(int(i)) for i in bad[:5])
            if np.any(self.singular[bad]):
                raise WorkspaceError(
                    f"forward kinematics: near-singular Jacobian at pose index(es) {first}"
                    f" ({bad.size} of {self.ok.size} poses failed)"
                )
            raise ConvergenceError(
                f"forward kinematics did not converge at pose index(es) {first}"
                f" (max leg error {self.leg_error[bad].max():.3g} m;"
                f" {bad.size} of {self.ok.size} poses failed)"
            )
        return self


def initial_guess(design: Design) -> tuple[Array, Array]:
    """A pose (3,), (3, 3) near mid-stroke: centroids aligned, height from the mean leg."""
    q_mid = 0.0 if design.stroke is None else 0.5 * (design.stroke[0] + design.stroke[1])
    length = float(np.mean(design.leg_offsets + design.leg_scales * q_mid))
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
        with np.errstate(invalid="ignore"):
            out[finite] = _norm_1(Jf) * _norm_1(_inverse(Jf))  # NaN where singular
    out[np.isnan(out)] = np.inf
    return out


def _norm_1(M: Array) -> Array:
    """Matrix 1-norms (n,) of (n, k, k): the largest absolute column sum.

    Unrolled over the k rows and columns: numpy's reductions over a short axis cost
    several times more than k - 1 whole-array additions.
    """
    A = np.abs(M)
    sums = A[:, 0].copy()
    for k in range(1, A.shape[1]):
        sums += A[:, k]
    out: Array = sums[:, 0].copy()
    for k in range(1, sums.shape[1]):
        np.maximum(out, sums[:, k], out=out)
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

    Cost: poses are iterated together, in chunks, in a poses-last layout
    (calib.mechanism.fk_newton: a Newton step is ~50 whole-batch operations, no LAPACK call per
    pose), and a pose leaves the batch once converged. From the shared default start the
    first step shares one J_x. Near the solution J_x is inverted once and the inverse
    serves the remaining (chord) steps and the condition check (an upper bound within
    ~1e-4 of the exact value, the exact value wherever the bound exceeds
    SINGULAR_CONDITION, so `singular` is decided as by the exact condition number).
    """
    q_arr = np.atleast_2d(np.asarray(q, dtype=float))
    if q_arr.ndim != 2 or q_arr.shape[1] != N_LEGS:
        raise ValueError(f"q: expected shape (n, {N_LEGS}), got {q_arr.shape}")
    n = q_arr.shape[0]
    target = design.leg_offsets[:, None] + design.leg_scales[:, None] * q_arr.T  # (6, n)
    shared_start = p0 is None and R0 is None
    if p0 is None or R0 is None:
        guess_p, guess_R = _home_or_guess(design)
    p_in = np.broadcast_to(np.asarray(guess_p if p0 is None else p0, dtype=float), (n, 3))
    R_in = np.broadcast_to(np.asarray(guess_R if R0 is None else R0, dtype=float), (n, 3, 3))
    # Legs in the pivot order of J_x at the first start: the Gaussian eliminations then
    # rarely exchange rows (leg order changes neither leg errors nor condition numbers).
    J_start = inverse_jacobian(design, p_in[:1], R_in[:1])[0] if n else np.eye(N_LEGS)
    order = fkn.pivot_order(J_start)
    A, b = fkn.joint_matrix(design.platform_joints[order]), design.base_joints[order]
    # All poses start at one pose, so the first Newton step shares one J_x^-1.
    X0 = _solve(J_start[order][None], np.eye(N_LEGS)[None])[0] if shared_start else None
    scale = _rotation_scale(design)
    p, R = np.empty((3, n)), np.empty((3, 3, n))
    err_max, cond = np.empty(n), np.empty(n)
    iterations = np.zeros(n, dtype=np.int64)
    # In chunks whose arrays stay in cache (`_CHUNK`).
    for lo in range(0, n, _CHUNK):
        c = slice(lo, min(lo + _CHUNK, n))
        p[:, c], R[:, :, c], err_max[c], iterations[c], cond[c] = fkn.newton(
            A,
            b,
            target[order, c],
            p_in[c].T,
            R_in[c].transpose(1, 2, 0),
            X0,
            tol,
            max_iter,
            scale,
            SINGULAR_CONDITION,
        )
    leg_error = np.nan_to_num(err_max, nan=np.inf)
    converged = leg_error <= tol
    singular = cond > SINGULAR_CONDITION
    positions = np.ascontiguousarray(p.T)
    rotations = np.ascontiguousarray(R.transpose(2, 0, 1))
    return FKResult(positions, rotations, converged, singular, iterations, leg_error)


# Poses iterated together: ~2 MB of state and temporaries, about a core's L2 cache.
_CHUNK = 2048


def _inverse(J: Array) -> Array:
    """Batched inverse (m, 6, 6); a singular or non-finite J gives NaN for its pose."""
    return _solve(J, np.broadcast_to(np.eye(N_LEGS), J.shape))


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
