"""One warm-started forward-kinematics tick as a compiled kernel (numba), for
calib.mechanism.fk_single.

A tick is ~2.8 kflop of 6x6 arithmetic; numpy spends ~10 us of call overhead on each of
its dozen small operations, so a numpy tick costs 100-200 us whatever the arithmetic.
The loops below are compiled by numba to machine code (one call, ~1-3 us a tick).

numba is imported only when `load_tick` is first called (the forward kinematics of a
controller), never by `calib identify` or the bench, whose start-up it would double.
`cache=True` keeps the compiled code in `__pycache__` beside this file (or numba's user
cache directory when that is read-only), so only the first process ever compiles (a
few seconds); later processes load it. With neither writable, each process compiles
(`cached()` says so). Without numba the same function runs as plain Python (correct,
~1000x slower): `compiled()` says which.

The kernel is the algorithm of calib.mechanism.fk (Newton steps, the inverse reused for chord steps
while they contract by 1e-2, the scaled 1-norm condition number at the solution) from
the previous pose extrapolated at constant velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
# Kernel status codes (see `tick`).
OK, NOT_CONVERGED, SINGULAR = 0, 1, 2
# A chord step must shrink the leg error at least this much, else J_x is inverted afresh
# (as calib.mechanism.fk).
_CHORD_CONTRACTION = 1e-2

_loaded: list[Callable[..., int]] = []
_is_compiled: list[bool] = []
_is_cached: list[bool] = []


def _inverse(J: Array, X: Array) -> bool:
    """X <- J^-1 (6, 6) by Gauss-Jordan with partial pivoting; False when J is singular."""
    A = J.copy()
    for i in range(6):
        for j in range(6):
            X[i, j] = 1.0 if i == j else 0.0
    for k in range(6):
        p = k
        for i in range(k + 1, 6):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        if not abs(A[p, k]) > 0.0:  # zero or NaN
            return False
        if p != k:
            for j in range(6):
                A[k, j], A[p, j] = A[p, j], A[k, j]
                X[k, j], X[p, j] = X[p, j], X[k, j]
        d = 1.0 / A[k, k]
        for j in range(6):
            A[k, j] *= d
            X[k, j] *= d
        for i in range(6):
            if i != k:
                f = A[i, k]
                if f != 0.0:
                    for j in range(6):
                        A[i, j] -= f * A[k, j]
                        X[i, j] -= f * X[k, j]
    return True


def _legs(
    a: Array,
    b: Array,
    p: Array,
    R: Array,
    target: Array,
    Ra: Array,
    legs: Array,
    lengths: Array,
    err: Array,
) -> float:
    """Fill R a_i, l_i = p + R a_i - b_i, |l_i|, target - |l_i| (6, ...); max |err| [m]."""
    worst = 0.0
    for i in range(6):
        for r in range(3):
            Ra[i, r] = R[r, 0] * a[i, 0] + R[r, 1] * a[i, 1] + R[r, 2] * a[i, 2]
            legs[i, r] = Ra[i, r] + p[r] - b[i, r]
        lengths[i] = math.sqrt(legs[i, 0] ** 2 + legs[i, 1] ** 2 + legs[i, 2] ** 2)
        err[i] = target[i] - lengths[i]
        e = abs(err[i])
        if not e <= worst:  # NaN propagates
            worst = e
    return worst


def _jacobian(Ra: Array, legs: Array, lengths: Array, J: Array) -> None:
    """J_x (6, 6): rows [u_i, R a_i x u_i] (calib.mechanism.ik.inverse_jacobian)."""
    for i in range(6):
        ux, uy, uz = legs[i, 0] / lengths[i], legs[i, 1] / lengths[i], legs[i, 2] / lengths[i]
        J[i, 0], J[i, 1], J[i, 2] = ux, uy, uz
        J[i, 3] = Ra[i, 1] * uz - Ra[i, 2] * uy
        J[i, 4] = Ra[i, 2] * ux - Ra[i, 0] * uz
        J[i, 5] = Ra[i, 0] * uy - Ra[i, 1] * ux


def _rotate(w0: float, w1: float, w2: float, R: Array, out: Array) -> None:
    """out <- exp([w]x) R (3, 3) for a rotation vector w [rad] (Rodrigues, as
    calib.mechanism.rotations)."""
    theta2 = w0 * w0 + w1 * w1 + w2 * w2
    if not math.isfinite(theta2):  # a singular step: the caller sees NaN leg errors
        out[:, :] = math.nan
        return
    theta = math.sqrt(theta2)
    if theta < 1e-4:
        # Series to round-off: the next terms are theta^4/120 and theta^4/720 < 1e-18.
        sa, sb = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        sa, sb = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    E = np.empty((3, 3))
    E[0, 0] = 1.0 - sb * (w1 * w1 + w2 * w2)
    E[1, 1] = 1.0 - sb * (w0 * w0 + w2 * w2)
    E[2, 2] = 1.0 - sb * (w0 * w0 + w1 * w1)
    E[0, 1], E[1, 0] = sb * w0 * w1 - sa * w2, sb * w0 * w1 + sa * w2
    E[0, 2], E[2, 0] = sb * w0 * w2 + sa * w1, sb * w0 * w2 - sa * w1
    E[1, 2], E[2, 1] = sb * w1 * w2 - sa * w0, sb * w1 * w2 + sa * w0
    for r in range(3):
        for c in range(3):
            out[r, c] = E[r, 0] * R[0, c] + E[r, 1] * R[1, c] + E[r, 2] * R[2, c]


def _condition(J: Array, X: Array, scale: float) -> float:
    """The scaled 1-norm condition number of J (6, 6) from its inverse X (6, 6): J's
    rotation columns / scale, X's rotation rows * scale (calib.mechanism.fk)."""
    norm_j, norm_x = 0.0, 0.0
    for j in range(6):
        cj, cx = 0.0, 0.0
        for i in range(6):
            cj += abs(J[i, j])
            cx += abs(X[i, j]) * (scale if i >= 3 else 1.0)
        norm_j = max(norm_j, cj / scale if j >= 3 else cj)
        norm_x = max(norm_x, cx)
    return norm_j * norm_x


def _orthonormalise(Q: Array, out: Array) -> None:
    """One Newton-Schulz step of the rotation Q (3, 3) into `out`: it keeps R orthonormal to
    round-off (the velocity's product of rotations would otherwise feed its own round-off
    back, doubling it every call)."""
    M = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            M[r, c] = Q[0, r] * Q[0, c] + Q[1, r] * Q[1, c] + Q[2, r] * Q[2, c]  # Q^T Q
    for r in range(3):
        for c in range(3):
            QM = Q[r, 0] * M[0, c] + Q[r, 1] * M[1, c] + Q[r, 2] * M[2, c]
            out[r, c] = 1.5 * Q[r, c] - 0.5 * QM


def _record_move(
    P: Array, Q: Array, p: Array, R: Array, dp: Array, dR: Array, small: float
) -> float:
    """The move from (p, R) to the solution (P, Q) into dp (3,), dR (3, 3); 1.0 when the
    next call may extrapolate it, else 0.0. Only a small move is extrapolated: after a jump
    (the first call from home, a reset) constant velocity would overshoot."""
    moved = 0.0
    for r in range(3):
        dp[r] = P[r] - p[r]
        moved += dp[r] * dp[r]
    trace = 0.0
    for r in range(3):
        for c in range(3):
            dR[r, c] = Q[r, 0] * R[c, 0] + Q[r, 1] * R[c, 1] + Q[r, 2] * R[c, 2]
        trace += dR[r, r]
    return 1.0 if moved <= small * small and trace >= 3.0 - 1e-4 else 0.0


def tick(
    a: Array,
    b: Array,
    target: Array,
    p: Array,
    R: Array,
    dp: Array,
    dR: Array,
    state: Array,
    out: Array,
) -> int:
    """Solve one pose in place; returns OK, NOT_CONVERGED or SINGULAR.

    a, b: (6, 3) platform and base joints [m]; target: (6,) leg lengths L0 + s q [m].
    p (3,), R (3, 3): the last pose, replaced by the solution when OK. dp (3,), dR (3, 3):
    the last move, replaced by this one. state (6,): [tol, max_iter, rotation scale,
    extrapolate (1/0), small-move limit [m], unused]; state[3] is updated.
    out (2,): max leg error [m] and condition number at return.
    """
    tol, max_iter, scale, small = state[0], int(state[1]), state[2], state[4]
    P, Q = p.copy(), R.copy()
    if state[3] != 0.0:
        for r in range(3):
            P[r] += dp[r]
        for r in range(3):
            for c in range(3):
                Q[r, c] = dR[r, 0] * R[0, c] + dR[r, 1] * R[1, c] + dR[r, 2] * R[2, c]
    Ra, legs = np.empty((6, 3)), np.empty((6, 3))
    lengths, err = np.empty(6), np.empty(6)
    J, X = np.empty((6, 6)), np.empty((6, 6))
    Q2 = np.empty((3, 3))
    err_max = _legs(a, b, P, Q, target, Ra, legs, lengths, err)
    have_inverse = False
    for _ in range(max_iter):
        if err_max <= tol or not math.isfinite(err_max):
            break
        if not have_inverse:
            _jacobian(Ra, legs, lengths, J)
            if not _inverse(J, X):
                err_max = math.inf
                break
            have_inverse = True
        s = np.zeros(6)
        for i in range(6):
            for j in range(6):
                s[i] += X[i, j] * err[j]
        for r in range(3):
            P[r] += s[r]
        _rotate(s[3], s[4], s[5], Q, Q2)
        Q[:, :] = Q2
        new_max = _legs(a, b, P, Q, target, Ra, legs, lengths, err)
        # Chord steps with this inverse while they contract well (as calib.mechanism.fk).
        if not new_max <= max(_CHORD_CONTRACTION * err_max, tol):
            have_inverse = False
        err_max = new_max
    out[0], out[1] = err_max, math.inf
    if not err_max <= tol:
        state[3] = 0.0
        return NOT_CONVERGED
    if not have_inverse:
        _jacobian(Ra, legs, lengths, J)
        if not _inverse(J, X):
            state[3] = 0.0
            return SINGULAR
    # Scaled 1-norm condition number (calib.mechanism.fk): J's rotation columns / scale, X's
    # rotation rows * scale. J and X are from a step or two before the solution (the
    # chord steps contracted by < 1e-2), so this is within ~1e-2 of the exact value.
    out[1] = _condition(J, X, scale)
    if not out[1] <= state[5]:
        state[3] = 0.0
        return SINGULAR
    _orthonormalise(Q, Q2)
    state[3] = _record_move(P, Q2, p, R, dp, dR, small)
    p[:] = P
    R[:, :] = Q2
    return OK


# The plain helpers, kept for `_jit` (which rebinds their module names to compiled ones).
_HELPERS = (_inverse, _legs, _jacobian, _rotate, _condition, _orthonormalise, _record_move)


def load_tick() -> Callable[..., int]:
    """`tick` compiled by numba (imported here, on first use), or plain `tick` without it."""
    if not _loaded:
        try:
            import numba
        except ImportError:  # the plain function is correct, only slow
            _loaded.append(tick)
            _is_compiled.append(False)
        else:
            try:
                kernel = _jit(numba.njit, cache=True)
            except RuntimeError:
                # No writable cache anywhere (a read-only install and no writable user
                # cache folder): numba refuses `cache=True`; compile for this process only.
                kernel = _jit(numba.njit, cache=False)
                _is_cached.append(False)
            else:
                _is_cached.append(True)
            _loaded.append(kernel)
            _is_compiled.append(True)
    return _loaded[0]


def _jit(njit: Any, cache: bool) -> Callable[..., int]:
    """`tick` with its helpers inlined (numba's IR inlining), compiled by `njit`."""
    for helper in _HELPERS:
        globals()[helper.__name__] = njit(cache=cache, inline="always")(helper)
    compiled_tick: Callable[..., int] = njit(cache=cache, nogil=True)(tick)
    return compiled_tick


def compiled() -> bool:
    """True when `load_tick` returned numba-compiled code."""
    load_tick()
    return _is_compiled[0]


def cached() -> bool:
    """True when the compiled code is kept in numba's cache for the next process."""
    load_tick()
    return bool(_is_cached and _is_cached[0])
