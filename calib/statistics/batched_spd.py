"""Batched linear algebra of many small symmetric positive definite matrices.

The exchange (calib.planning.exchange) scores thousands of candidates at once through their
(6, 6) matrices. LAPACK's batched calls loop over the batch with per-matrix overhead;
here the batch runs along the *last* axis, (k, k, n), so each elimination step is a few
contiguous whole-array operations over all n matrices: 2-3x faster for k = 6.

No pivoting: the matrices are I + (positive semi-definite), whose pivots are >= 1 in
exact arithmetic. Where round-off still makes a pivot non-positive (a huge, nearly
singular G), those matrices are redone by LAPACK with partial pivoting.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def to_last(A: Array) -> Array:
    """(n, k, k) -> contiguous (k, k, n)."""
    return np.ascontiguousarray(np.moveaxis(A, 0, -1))


def spd_logdet(S: Array) -> Array:
    """log det S_c (n,) for symmetric positive definite S (k, k, n), by LDL^T elimination."""
    A = S.copy()
    k = A.shape[0]
    out = np.zeros(A.shape[2])
    ok = np.ones(A.shape[2], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(k):
            d = A[j, j]
            ok &= d > 0
            out += np.log(np.where(d > 0, d, 1.0))
            if j + 1 < k:
                lower = A[j + 1 :, j] / d
                A[j + 1 :, j + 1 :] -= lower[:, None, :] * A[None, j, j + 1 :]
    ok &= np.isfinite(out)
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        out[bad] = np.linalg.slogdet(np.moveaxis(S[:, :, bad], -1, 0))[1]
    return out


def spd_trace_solve(S: Array, H: Array) -> Array:
    """trace(S_c^-1 H_c) (n,) for S (k, k, n) positive definite and any H (k, k, n).

    Gaussian elimination of [S | H] to upper-triangular form, then back substitution.
    """
    k = S.shape[0]
    A = np.concatenate([S, H], axis=1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for j in range(k - 1):
            factor = A[j + 1 :, j] / A[j, j]
            A[j + 1 :, j:] -= factor[:, None, :] * A[None, j, j:]
        U, R = A[:, :k], A[:, k:]
        ok = np.all(np.diagonal(U) > 0, axis=-1)  # (n,): the pivots
        X = np.empty_like(R)
        for i in range(k - 1, -1, -1):
            acc = R[i].copy()
            for m in range(i + 1, k):
                acc -= U[i, m][None, :] * X[m]
            X[i] = acc / U[i, i][None, :]
    out: Array = np.einsum("iin->n", X)
    ok &= np.isfinite(out)
    if not np.all(ok):
        bad = np.flatnonzero(~ok)
        Sb, Hb = np.moveaxis(S[:, :, bad], -1, 0), np.moveaxis(H[:, :, bad], -1, 0)
        out[bad] = np.trace(np.linalg.solve(Sb, Hb), axis1=1, axis2=2)
    return out
