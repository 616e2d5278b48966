"""Forward kinematics one pose at a time, warm-started from the previous one (controllers).

A controller that compensates at 1 kHz solves one pose per tick from leg readings that
moved little since the last tick. Batched `calib.mechanism.fk.forward_kinematics` is built for many
poses and pays a full home solve and array bookkeeping per call; this solver keeps the
last pose and its velocity and takes Newton steps from the extrapolated pose, so a
typical tick is one Newton and one chord step of 6x6 arithmetic, compiled
(calib.mechanism.fk_kernel: numba, imported on the first tick, not before). The same checks as the
batched solver: a pose that does not converge, or where J_x is near-singular (1-norm
condition number, rotations scaled by the platform size, above
calib.mechanism.fk.SINGULAR_CONDITION), raises instead of being returned.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import ConvergenceError, WorkspaceError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.fk import DEFAULT_TOLERANCE, SINGULAR_CONDITION, home_pose
from calib.mechanism.fk_kernel import NOT_CONVERGED, OK, load_tick

Array = NDArray[np.float64]


class SinglePoseFK:
    """Warm-started forward kinematics of one pose per call.

    Each call starts from the last pose extrapolated at constant velocity (a smooth
    trajectory then starts ~1e-7 m away), takes Newton steps (one is typical), and checks
    the condition number with the inverse Jacobian it already formed.

    Args:
        design: the geometry (L = L0 + s q).
        p0, R0: the starting pose (3,), (3, 3); default the home pose.
        tol: leg-length tolerance [m].
        max_iter: steps per call before ConvergenceError.
    """

    def __init__(
        self,
        design: Design,
        p0: ArrayLike | None = None,
        R0: ArrayLike | None = None,
        tol: float = DEFAULT_TOLERANCE,
        max_iter: int = 30,
    ) -> None:
        hp, hR = home_pose(design) if p0 is None or R0 is None else (p0, R0)
        self._a = np.ascontiguousarray(design.platform_joints, dtype=float)
        self._b = np.ascontiguousarray(design.base_joints, dtype=float)
        self._L0 = np.array(design.leg_offsets, dtype=float)
        self._s = np.array(design.leg_scales, dtype=float)
        a = self._a
        scale = float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1)))) or 1.0
        # Kernel settings and the extrapolation flag (calib.mechanism.fk_kernel.tick's `state`).
        # Extrapolate only after a move below 1 % of the leg length (not after a jump).
        small = 1e-2 * float(self._L0.mean())
        self._state = np.array([tol, max_iter, scale, 0.0, small, SINGULAR_CONDITION])
        # The last solved pose (the next call's start), updated in place by the kernel.
        self.p = np.array(hp, dtype=float).reshape(3)
        self.R = np.array(hR, dtype=float).reshape(3, 3)
        self._dp, self._dR = np.zeros(3), np.eye(3)
        self._out = np.zeros(2)
        self._tick = load_tick()
        self.tol, self.max_iter = tol, max_iter
        # Compile or load the kernel now (seconds the first time on a machine, ~0.5 s
        # from numba's cache after) rather than in the first control tick.
        self._warm_up()

    def _warm_up(self) -> None:
        """One tick at the start pose on copies of the state (its result is discarded)."""
        legs = self.p + self._a @ self.R.T - self._b
        target = np.sqrt(np.sum(legs**2, axis=1))
        state = self._state.copy()
        state[3] = 0.0
        self._tick(
            self._a, self._b, target, self.p.copy(), self.R.copy(), np.zeros(3), np.eye(3),
            state, np.zeros(2),
        )  # fmt: skip

    def reset(self, p0: ArrayLike, R0: ArrayLike) -> None:
        """Start the next call from (p0, R0) without extrapolation (after a jump)."""
        self.p[:] = np.asarray(p0, dtype=float).reshape(3)
        self.R[:, :] = np.asarray(R0, dtype=float).reshape(3, 3)
        self._state[3] = 0.0

    def solve(self, q: ArrayLike) -> tuple[Array, Array]:
        """The pose (3,), (3, 3) whose legs read q (6,) [m]; becomes the next start."""
        target = self._L0 + self._s * np.asarray(q, dtype=float).reshape(N_LEGS)
        status = self._tick(
            self._a, self._b, target, self.p, self.R, self._dp, self._dR, self._state, self._out
        )
        if status == OK:
            return self.p.copy(), self.R.copy()
        if status == NOT_CONVERGED:
            raise ConvergenceError(
                f"forward kinematics did not converge in {self.max_iter} steps (leg error "
                f"{self._out[0]:.3g} m)"
            )
        raise WorkspaceError(
            f"forward kinematics: near-singular Jacobian (condition number {self._out[1]:.3g})"
        )
