"""Cholesky factors of many small SPD matrices, vectorised over the batch.

numpy's batched LAPACK calls pay a per-matrix overhead (~1-3 us for 6x6) that dominates
when there are 1e5 of them; an unrolled Cholesky and triangular inverse written as
whole-batch array operations costs a few dozen vector operations for the batch instead.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.statistics.whiten import whitening

Array = NDArray[np.float64]


def cholesky_inverse(C: Array) -> Array:
    """L^-1 (n, d, d) with L L^T = C (n, d, d) symmetric positive definite.

    Raises calib.statistics.whiten's IdentifiabilityError, naming the first pose, when some C is not
    positive definite.
    """
    n, d, _ = C.shape
    L = np.zeros((d, d, n))
    Ct = np.moveaxis(C, 0, -1)  # (d, d, n): contiguous rows per entry
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(d):
            diag = Ct[j, j] - np.sum(L[j, :j] ** 2, axis=0)
            L[j, j] = np.sqrt(diag)
            for i in range(j + 1, d):
                L[i, j] = (Ct[i, j] - np.sum(L[i, :j] * L[j, :j], axis=0)) / L[j, j]
        X = np.zeros((d, d, n))
        for j in range(d):
            X[j, j] = 1.0 / L[j, j]
            for i in range(j + 1, d):
                X[i, j] = -np.sum(L[i, j:i] * X[j:i, j], axis=0) / L[i, i]
    out = np.ascontiguousarray(np.moveaxis(X, -1, 0))
    if not np.all(np.isfinite(out)):
        whitening(C)  # raises, naming the pose
    return out
