"""Forward kinematics of any chain kind: actuator coordinates -> platform pose, by Newton.

All poses are iterated together on the chains' residuals r(x) (n, 6): the step solves
dr/dx dx = -r (numpy's batched solve), p += dp, R <- exp(dphi) R; a pose leaves the batch
once its largest residual is below the tolerance. As calib.mechanism.fk does for UPS,
each pose reports whether it converged and whether the pose Jacobian was near-singular
there (the 1-norm condition number with rotations scaled by the platform size), so a
wrong pose is never returned silently.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism import fk_newton as fkn
from calib.mechanism.chains.interface import ChainSet, actuators
from calib.mechanism.design import N_LEGS
from calib.mechanism.fk import DEFAULT_TOLERANCE, SINGULAR_CONDITION, FKResult
from calib.mechanism.rotations import rotvec_to_matrix

Array = NDArray[np.float64]


def rotation_scale(chains: ChainSet) -> float:
    """The platform's size [m]: turns the rotation columns of dr/dx into lengths."""
    a = chains.platform_joints
    return float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1)))) or 1.0


def condition_numbers(chains: ChainSet, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
    """1-norm condition numbers (n,) of dr/dx at poses (n, 3), (n, 3, 3) and actuators
    q (n, 6), rotation columns scaled by the platform size (calib.mechanism.fk's measure:
    above SINGULAR_CONDITION a pose is near-singular); inf where singular."""
    J = np.ascontiguousarray(chains.pose_jacobian(p, R, q).transpose(1, 2, 0))
    return fkn.scaled_condition(J, rotation_scale(chains))


def mid_stroke(chains: ChainSet) -> float:
    """The middle of the stroke (0 without one) [m or rad]."""
    return 0.0 if chains.stroke is None else 0.5 * (chains.stroke[0] + chains.stroke[1])


def initial_guess(chains: ChainSet) -> tuple[Array, Array]:
    """A pose (3,), (3, 3) near mid-stroke: the rods' base-side joints and the platform
    joints centred above each other, the height from the mean rod length and reach."""
    q = np.full((1, N_LEGS), mid_stroke(chains))
    c = chains.base_side_joints(q)[0]
    length = float(np.mean(chains.rod_lengths(q)))
    a = chains.platform_joints
    offset = c.mean(axis=0) - a.mean(axis=0)
    reach = np.linalg.norm(a[:, :2] + offset[:2] - c[:, :2], axis=1)
    height = float(np.sqrt(max(length**2 - float(np.mean(reach**2)), (0.5 * length) ** 2)))
    return offset + np.array([0.0, 0.0, height]), np.eye(3)


def home_pose(chains: ChainSet) -> tuple[Array, Array]:
    """The pose (3,), (3, 3) at mid-stroke of every actuator, from `initial_guess`."""
    p0, R0 = initial_guess(chains)
    result = forward_kinematics(chains, np.full((1, N_LEGS), mid_stroke(chains)), p0, R0)
    result.raise_on_failure()
    return result.positions[0], result.rotations[0]


def forward_kinematics(
    chains: ChainSet,
    q: ArrayLike,
    p0: ArrayLike | None = None,
    R0: ArrayLike | None = None,
    *,
    tol: float = DEFAULT_TOLERANCE,
    max_iter: int = 30,
) -> FKResult:
    """Poses (n, 3), (n, 3, 3) at actuator coordinates q (n, 6) [m or rad].

    Starts from p0 (n, 3) or (3,), R0 (n, 3, 3) or (3, 3); by default from the home pose
    (`home_pose`). A pose whose step is not finite stops and is reported unconverged.
    """
    q_arr = actuators(np.atleast_2d(np.asarray(q, dtype=float)))
    n = q_arr.shape[0]
    if p0 is None or R0 is None:
        guess_p, guess_R = home_pose(chains)
    p = np.broadcast_to(np.asarray(guess_p if p0 is None else p0, dtype=float), (n, 3)).copy()
    R = np.broadcast_to(np.asarray(guess_R if R0 is None else R0, dtype=float), (n, 3, 3)).copy()
    iterations = np.zeros(n, dtype=np.int64)
    r = chains.residuals(p, R, q_arr)
    err = np.max(np.abs(r), axis=1) if n else np.zeros(0)
    active = np.flatnonzero(err > tol)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(max_iter):
            if active.size == 0:
                break
            pa, Ra, qa = p[active], R[active], q_arr[active]
            step = _newton_steps(chains.pose_jacobian(pa, Ra, qa), r[active])
            finite = np.all(np.isfinite(step), axis=1)
            step[~finite] = 0.0
            p[active] = pa + step[:, :3]
            R[active] = rotvec_to_matrix(step[:, 3:]) @ Ra
            r[active] = chains.residuals(p[active], R[active], qa)
            e = np.max(np.abs(r[active]), axis=1)
            e[~finite] = np.nan
            err[active] = e
            iterations[active] += 1
            active = active[np.isfinite(e) & (e > tol)]
        cond = condition_numbers(chains, p, R, q_arr)
    leg_error = np.nan_to_num(err, nan=np.inf)
    return FKResult(p, R, leg_error <= tol, cond > SINGULAR_CONDITION, iterations, leg_error)


def _newton_steps(J: Array, r: Array) -> Array:
    """dx (m, 6) with J dx = -r for J (m, 6, 6), r (m, 6); NaN where J is singular."""
    M = np.empty((6, 7, J.shape[0]))
    M[:, :6] = J.transpose(1, 2, 0)
    M[:, 6] = -r.T
    out: Array = np.ascontiguousarray(fkn.solve_batched(M)[:, 0].T)
    return out


def forward_kinematics_single(
    chains: ChainSet, q: ArrayLike, p0: ArrayLike, R0: ArrayLike, *, tol: float = DEFAULT_TOLERANCE
) -> tuple[Array, Array]:
    """One pose (3,), (3, 3) at actuators q (6,), warm-started from (p0 (3,), R0 (3, 3)).

    ConvergenceError or WorkspaceError (near-singular) instead of a wrong pose.
    """
    result = forward_kinematics(chains, np.asarray(q, dtype=float)[None], p0, R0, tol=tol)
    result.raise_on_failure()
    return result.positions[0], result.rotations[0]
