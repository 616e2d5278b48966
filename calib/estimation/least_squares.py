"""The Gauss-Newton step of a full-rank whitened system: min |w + A s|, QR accuracy.

A dense QR of A (m, k) costs ~2 m k^2 flops at a LAPACK speed well below the matrix
product's; the normal equations `A^T A s = -A^T w` cost half the flops at matrix-product
speed and a k x k Cholesky (4-7x faster for 600 x 66). They square the condition number:
a solve is accurate to rho ~ eps cond(A)^2 relative, so REFINEMENTS steps of iterative
refinement on the least-squares residual follow (`s += (A^T A)^-1 A^T (-w - A s)`,
Bjorck's corrected normal equations), each multiplying the error by rho. Where rho is not
small the QR step is taken instead: when the Cholesky fails or its condition number
exceeds MAX_CONDITION.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg.lapack as lapack
from numpy.typing import NDArray

Array = NDArray[np.float64]
# LAPACK's 1-norm estimate of cond(L), A^T A = L L^T; it sat 4-13x above cond(A) on the
# bench's campaigns (cond(A) 1e2-6e4). At 1e6, rho <= ~1e-4 and two refinements reach
# rho^3 ~ 1e-12, the order of a QR step's own round-off.
MAX_CONDITION = 1e6
REFINEMENTS = 2


def normal_equations_step(A: Array, w: Array) -> Array | None:
    """The refined normal-equations step (module doc), or None where it is not safe.

    A step it gives certifies cond(A) <= ~MAX_CONDITION (LAPACK's estimate is a lower
    bound, rarely by more than 10x): far inside full rank.
    """
    factor, info = lapack.dpotrf(A.T @ A, lower=1, clean=1)
    if info != 0:
        return None
    rcond, info = lapack.dtrcon(factor, norm="1", uplo="L")
    if info != 0 or not rcond * MAX_CONDITION >= 1.0:
        return None
    step: Array = lapack.dpotrs(factor, -(A.T @ w), lower=1)[0]
    for _ in range(REFINEMENTS):
        step += lapack.dpotrs(factor, A.T @ (-w - A @ step), lower=1)[0]
    return step


def qr_step(A: Array, w: Array) -> Array:
    """The step by one QR of [A | w]: R and Q^T w without forming Q."""
    k = A.shape[1]
    Rw = np.asarray(np.linalg.qr(np.column_stack([A, w]), mode="r"), dtype=np.float64)
    return np.asarray(np.linalg.solve(Rw[:k, :k], -Rw[:k, k]), dtype=np.float64)
