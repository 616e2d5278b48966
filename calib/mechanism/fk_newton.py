"""Batched Newton iteration of forward kinematics in a poses-last layout (for calib.mechanism.fk).

Arrays are (component, ..., pose): every operation runs over contiguous rows of n poses,
and the 6x6 systems of all poses are solved together by Gaussian elimination written as
whole-batch operations (`solve_batched`): ~50 vector operations for the batch instead
of one LAPACK call per pose (numpy's batched solve pays ~1 us of per-matrix overhead,
more than the ~300 flops of a 6x6 solve).

    R_j a_i   (6, 3, n) = one (18, 9) @ (9, n) product (the joints folded into a matrix)
    l_ij      (6, 3, n) = R_j a_i + p_j - b_i,  L_ij = |l_ij|,  e_ij = L0_i + s_i q_ij - L_ij
    J_x       (6, 6, n) rows [u_ij, R_j a_i x u_ij],  step = J_x^-1 e,  p += dp, R <- exp(dphi) R
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def joint_matrix(a: Array) -> Array:
    """(18, 9) A with (A @ R.reshape(9, n)).reshape(6, 3, n)[i, c] = (R_j a_i)[c]."""
    A = np.zeros((6, 3, 3, 3))
    for c in range(3):
        A[:, c, c, :] = a
    return A.reshape(18, 9)


@dataclass
class LegState:
    """Legs of m poses: R a (6, 3, m) [m], l (6, 3, m) [m], |l| (6, m) [m], e (6, m) [m]."""

    Ra: Array
    legs: Array
    lengths: Array
    err: Array

    def take(self, idx: NDArray[np.intp]) -> LegState:
        return LegState(
            self.Ra[..., idx], self.legs[..., idx], self.lengths[:, idx], self.err[:, idx]
        )

    def put(self, idx: NDArray[np.intp], part: LegState) -> None:
        self.Ra[..., idx], self.legs[..., idx] = part.Ra, part.legs
        self.lengths[:, idx], self.err[:, idx] = part.lengths, part.err


def evaluate(A: Array, b: Array, p: Array, R: Array, target: Array) -> LegState:
    """Legs at poses p (3, m), R (3, 3, m) for target lengths (6, m); A from joint_matrix."""
    m = p.shape[1]
    Ra = (A @ R.reshape(9, m)).reshape(6, 3, m)
    legs = Ra + p
    legs -= b[:, :, None]
    sq = legs * legs
    lengths = sq[:, 0] + sq[:, 1]
    lengths += sq[:, 2]
    np.sqrt(lengths, out=lengths)
    return LegState(Ra, legs, lengths, target - lengths)


def jacobian(s: LegState) -> Array:
    """J_x (6, 6, m): rows [u, R a x u] per leg (calib.mechanism.ik.inverse_jacobian)."""
    J = np.empty((6, 6, s.lengths.shape[1]))
    u = np.divide(s.legs, s.lengths[:, None, :], out=J[:, :3])
    Ra = s.Ra
    np.subtract(Ra[:, 1] * u[:, 2], Ra[:, 2] * u[:, 1], out=J[:, 3])
    np.subtract(Ra[:, 2] * u[:, 0], Ra[:, 0] * u[:, 2], out=J[:, 4])
    np.subtract(Ra[:, 0] * u[:, 1], Ra[:, 1] * u[:, 0], out=J[:, 5])
    return J


def pivot_order(J: Array) -> NDArray[np.intp]:
    """The row order (6,) that partial pivoting chooses for one J (6, 6).

    Legs put in this order once (the rows of every J_x near J then mostly have their
    pivots in place) leave `solve_batched` few row exchanges to make.
    """
    A = np.array(J, dtype=float)
    order = np.arange(A.shape[0])
    for k in range(A.shape[0]):
        p = k + int(np.argmax(np.abs(A[k:, k])))
        A[[k, p]], order[[k, p]] = A[[p, k]], order[[p, k]]
        if A[k, k] != 0.0:
            A[k + 1 :, k:] -= np.outer(A[k + 1 :, k] / A[k, k], A[k, k:])
    return order


# Threshold pivoting: a pivot within this factor of its column's largest entry is kept
# (element growth <= 1 + 1 / _TAU = 3 per step, against 2 for strict partial pivoting).
_TAU = 0.5


def solve_batched(M: Array) -> Array:
    """X (d, k, m) with J X = B for M = [J | B] (d, d + k, m); M is overwritten.

    Gaussian elimination with threshold partial pivoting (`_TAU`), pose by pose, as
    whole-batch operations: rows are exchanged only for the poses whose pivot is below
    _TAU of the column's largest (few, with rows in `pivot_order`). A singular or
    non-finite J gives NaN or inf for its pose, never an exception.
    """
    d = M.shape[0]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for k in range(d):
            if k < d - 1:
                col = np.abs(M[k:, k])
                swap = np.flatnonzero(col[0] < _TAU * col.max(axis=0))
                if swap.size:
                    rows = k + np.argmax(col[:, swap], axis=0)
                    top = M[k][:, swap]
                    M[k][:, swap] = M[rows, :, swap].T
                    M[rows, :, swap] = top.T
            inv = 1.0 / M[k, k]
            M[k, k + 1 :] *= inv
            if k < d - 1:
                M[k + 1 :, k + 1 :] -= M[k + 1 :, k, None] * M[k, k + 1 :]
        # Rows are now [I + U | C] with unit diagonal: back substitution.
        X = M[:, d:]
        for k in range(d - 2, -1, -1):
            X[k] -= np.einsum("jm,jkm->km", M[k, k + 1 : d], X[k + 1 :])
    return X


def rotate(w: Array, R: Array) -> Array:
    """exp([w]x) R (3, 3, m) for rotation vectors w (3, m) [rad] (Rodrigues' formula).

    exp([w]x) = I + a K + b K^2 with a = sin(t)/t, b = (1 - cos t)/t^2 written as
    2 (sin(t/2)/t)^2 (no cancellation at small t); t is floored at 1e-300, where sin(t)/t
    is exactly 1, so t = 0 needs no branch.
    """
    x, y, z = w
    xx, yy, zz = x * x, y * y, z * z
    t = np.sqrt(xx + yy + zz)
    np.maximum(t, 1e-300, out=t)
    a = np.sin(t)
    a /= t
    t *= 0.5
    half = np.sin(t)
    half /= t
    bb = half
    bb *= bb
    bb *= 0.5
    E = np.empty((3, 3, w.shape[1]))
    bxy, bxz, byz = bb * x * y, bb * x * z, bb * y * z
    ax, ay, az = a * x, a * y, a * z
    np.subtract(1.0, bb * (yy + zz), out=E[0, 0])
    np.subtract(1.0, bb * (xx + zz), out=E[1, 1])
    np.subtract(1.0, bb * (xx + yy), out=E[2, 2])
    np.subtract(bxy, az, out=E[0, 1])
    np.add(bxy, az, out=E[1, 0])
    np.add(bxz, ay, out=E[0, 2])
    np.subtract(bxz, ay, out=E[2, 0])
    np.subtract(byz, ax, out=E[1, 2])
    np.add(byz, ax, out=E[2, 1])
    out = np.empty_like(R)
    tmp = np.empty_like(R[0])
    for c in range(3):
        np.multiply(E[c, 0], R[0], out=out[c])
        out[c] += np.multiply(E[c, 1], R[1], out=tmp)
        out[c] += np.multiply(E[c, 2], R[2], out=tmp)
    return out


def norm_1(M: Array) -> Array:
    """Matrix 1-norms (m,) of (d, d, m): the largest absolute column sum."""
    sums = np.abs(M).sum(axis=0)  # (d, m): column sums
    out: Array = sums.max(axis=0)
    return out


def scaled_condition(J: Array, scale: float) -> Array:
    """1-norm condition numbers (m,) of J (6, 6, m) with rotation columns / scale
    (calib.mechanism.fk).

    Exact: the inverse by `solve_batched`; singular or non-finite J gives inf.
    """
    m = J.shape[2]
    Js = J.copy()
    Js[:, 3:] /= scale
    M = np.empty((6, 12, m))
    M[:, :6] = Js
    M[:, 6:] = np.eye(6)[:, :, None]
    X = solve_batched(M)
    with np.errstate(invalid="ignore", over="ignore"):
        cond = norm_1(Js) * norm_1(X)
    cond[~np.isfinite(cond)] = np.inf
    return cond


# Invert J_x (instead of solving) once the leg error is below this fraction of the leg
# length: the next Newton step then lands ~(1e-4)^2 * cond from the solution, and the
# inverse is within ~1e-4 * cond of the final J_x^-1, so chord steps with it contract
# by about that factor and it bounds the final condition number tightly.
INVERT_BELOW = 1e-4
# A chord step must shrink the leg error at least this much, else J_x is inverted afresh.
CHORD_CONTRACTION = 1e-2
# The inverse bounds the final condition number when |X J - I|_1 is below this (the bound
# is then within a factor (1 + eta) / (1 - eta) <= 1.23 of the exact value).
NEUMANN_LIMIT = 0.1
# An upper bound on |X J_X - I|_1 for the J_X that X was computed from (round-off,
# ~cond * 1e-16 * 6; far above it for any cond that passes the singularity test).
_INVERSION_ERROR = 1e-8


def condition_from_inverse(J: Array, X: Array, JX: Array, scale: float) -> Array:
    """Upper bounds (m,) on the scaled 1-norm condition numbers of J (6, 6, m), or NaN.

    X (6, 6, m) = JX^-1 for nearby Jacobians JX: with E = X J - I = X (J - JX) + (X JX - I),
    |J^-1|_1 <= |X|_1 / (1 - |E|_1) whenever |E|_1 < 1, and |E|_1 <= |X|_1 |J - JX|_1 +
    _INVERSION_ERROR costs no matrix product. NaN where that eta is not below NEUMANN_LIMIT
    (compute those exactly, `scaled_condition`).
    """
    D = np.ones(6)
    D[3:] = scale
    Xs = X * D[:, None, None]  # (J D^-1)^-1 = D X with D = diag(1, 1, 1, s, s, s)
    nx = norm_1(Xs)
    with np.errstate(invalid="ignore", over="ignore"):
        eta = nx * norm_1((J - JX) / D[None, :, None]) + _INVERSION_ERROR
        out = norm_1(J / D[None, :, None]) * nx / (1.0 - eta)
    out[~(eta < NEUMANN_LIMIT)] = np.nan
    return out


def newton(
    A: Array,
    b: Array,
    target: Array,
    p0: Array,
    R0: Array,
    X0: Array | None,
    tol: float,
    max_iter: int,
    scale: float,
    exact_above: float,
) -> tuple[Array, Array, Array, NDArray[np.int64], Array]:
    """Newton iteration of m poses (calib.mechanism.fk.forward_kinematics for one chunk).

    A (18, 9), b (6, 3): the joints (`joint_matrix`), legs in the caller's order;
    target (6, m) [m]; start p0 (3, m), R0 (3, 3, m); X0 (6, 6): a J_x^-1 shared by all
    starts for the first step, or None. Returns p (3, m), R (3, 3, m), the max leg error
    (m,) [m] (NaN where not finite), steps taken (m,), and the condition numbers (m,)
    at the returned poses: exact (`scaled_condition`) above `exact_above`, below it
    possibly the upper bound `condition_from_inverse` (so a test against `exact_above`
    decides as the exact value would).

    Far from the solution a step solves J_x; once a pose's leg error is below INVERT_BELOW
    of the leg length J_x is inverted instead (the same elimination carrying the identity)
    and the inverse serves the next (chord) steps while they contract by CHORD_CONTRACTION,
    and the condition check at the solution.
    """
    m = target.shape[1]
    p, R = np.ascontiguousarray(p0), np.ascontiguousarray(R0)
    iterations = np.zeros(m, dtype=np.int64)
    X, JX = np.empty((6, 6, m)), np.empty((6, 6, m))  # inverses and what they invert
    has_inverse = np.zeros(m, dtype=bool)
    invert_below = INVERT_BELOW * float(np.mean(np.abs(target))) if m else 0.0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        state = evaluate(A, b, p, R, target)
        err_max = np.max(np.abs(state.err), axis=0)
        active = err_max > tol
        for it in range(max_iter):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            # While most poses are active, step all of them (finished ones by exactly
            # zero, which leaves them bit-identical: exp(0) = I) to save the gathers.
            every = 2 * idx.size > m
            part = state if every else state.take(idx)
            if X0 is not None and it == 0:
                step = X0 @ part.err
            else:
                work = np.arange(m) if every else idx
                step = _steps(work, part, err_max, invert_below, X, JX, has_inverse)
            if every and idx.size < m:
                step[:, ~active] = 0.0
            p_s = (p if every else p[:, idx]) + step[:3]
            R_s = rotate(step[3:], R if every else R[:, :, idx])
            new = evaluate(A, b, p_s, R_s, target if every else target[:, idx])
            if every:
                p, R, state = p_s, R_s, new
            else:
                p[:, idx], R[:, :, idx] = p_s, R_s
                state.put(idx, new)
            e_s = np.max(np.abs(new.err), axis=0)
            if every and idx.size < m:
                e_s = e_s[idx]
            # A chord step that did not contract well means the inverse is stale: refresh.
            has_inverse[idx[e_s > CHORD_CONTRACTION * err_max[idx]]] = False
            err_max[idx] = e_s
            iterations[idx] += 1
            active[idx] = np.isfinite(e_s) & (e_s > tol)
        cond = _conditions(jacobian(state), X, JX, has_inverse, scale, exact_above)
    return p, R, err_max, iterations, cond


def _conditions(
    J: Array, X: Array, JX: Array, has_inverse: NDArray[np.bool_], scale: float, exact_above: float
) -> Array:
    """The condition numbers (m,) of J (6, 6, m) for `newton`: from the inverses X where
    a pose has one (`has_inverse` (m,), JX what they invert), exact above `exact_above`."""
    m = J.shape[-1]
    cond = np.full(m, np.nan)
    hi = np.flatnonzero(has_inverse)
    if hi.size == m:
        cond = condition_from_inverse(J, X, JX, scale)
    elif hi.size:
        cond[hi] = condition_from_inverse(J[..., hi], X[..., hi], JX[..., hi], scale)
    # Where the bound exceeds the limit, the exact value decides (the bound is loose
    # by up to NEUMANN_LIMIT, which would flag poses just below the limit).
    rest = np.flatnonzero(~(cond <= exact_above))
    if rest.size:
        cond[rest] = scaled_condition(J[..., rest], scale)
    return cond


def _matvec(X: Array, e: Array) -> Array:
    """X e (6, m) for X (6, 6, m), e (6, m): six whole-batch multiply-adds."""
    out: Array = X[:, 0] * e[0]
    for j in range(1, 6):
        out += X[:, j] * e[j]
    return out


def _steps(
    idx: NDArray[np.intp],
    part: LegState,
    err_max: Array,
    invert_below: float,
    X: Array,
    JX: Array,
    has_inverse: NDArray[np.bool_],
) -> Array:
    """Pose steps (6, k) of the active poses idx (k,); updates X, JX, has_inverse in place.

    Poses holding an inverse take a chord step with it; the others linearise afresh and
    solve (far from the solution) or invert J_x (near it) and keep the inverse.
    """
    k = idx.size
    step = np.empty((6, k))
    chord = has_inverse[idx]
    groups = (np.flatnonzero(chord), np.flatnonzero(~chord))
    m = X.shape[2]
    if groups[0].size == m:  # every pose of the chunk: no gathers
        step[:] = _matvec(X, part.err)
    elif groups[0].size:
        c = groups[0]
        step[:, c] = _matvec(X[..., idx[c]], part.err[:, c])
    if groups[1].size:
        f = groups[1]
        sub = part if f.size == k else part.take(f)
        J = jacobian(sub)
        near = err_max[idx[f]] <= invert_below
        width = 13 if near.any() else 7
        M = np.empty((6, width, f.size))
        M[:, :6] = J
        M[:, 6] = sub.err
        if width == 13:
            M[:, 7:] = np.eye(6)[:, :, None]
        sol = solve_batched(M)
        if f.size == k:
            step = np.ascontiguousarray(sol[:, 0])
        else:
            step[:, f] = sol[:, 0]
        if width == 13 and f.size == m and near.all():  # every pose of the chunk
            X[:], JX[:] = sol[:, 1:], J
            has_inverse[:] = np.all(np.isfinite(X), axis=(0, 1))
        elif width == 13:
            n_i = idx[f[near]]
            X[..., n_i] = sol[:, 1:, near]
            JX[..., n_i] = J[..., near]
            has_inverse[n_i] = np.all(np.isfinite(sol[:, 1:, near]), axis=(0, 1))
    return step
