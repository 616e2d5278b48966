"""Whitening of correlated residuals and the inverse normal matrix of a whitened system."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import IdentifiabilityError
from calib.files.textfile import csv_line

Array = NDArray[np.float64]


def whitening(C: Array, rows: ArrayLike | None = None) -> Array:
    """Lower Cholesky factors L_j (n, 6, 6) with L_j L_j^T = C_j; L^-1 r is white.

    Raises IdentifiabilityError naming the file line of the first pose (`rows`: the poses'
    data rows, when a subset) where
    C_j is not positive definite (noise model that cannot weight, or a singular pose).
    """
    try:
        L = np.asarray(np.linalg.cholesky(C), dtype=float)
        if np.all(np.isfinite(L)):
            return L
    except np.linalg.LinAlgError:
        pass
    for j in range(C.shape[0]):
        eig = np.linalg.eigvalsh(C[j])
        if not (np.all(np.isfinite(eig)) and eig.min() > 0):
            row = j if rows is None else int(np.asarray(rows)[j])
            raise IdentifiabilityError(
                f"line {csv_line(row)}: residual covariance is not positive definite (smallest "
                f"eigenvalue {eig.min():.3g} m^2): the noise model gives no weight there"
            )
    raise IdentifiabilityError("residual covariance: Cholesky factorisation failed")


def inverse_from_whitened(W: Array) -> Array:
    """(W^T W)^-1 (p, p) from a full-rank whitened Jacobian W (m, p), via QR for accuracy."""
    return inverse_from_triangle(triangular_factor(W))


def triangular_factor(W: Array) -> Array:
    """R (p, p) of the QR factorisation of W (m, p), m >= p."""
    return np.asarray(np.linalg.qr(W, mode="r"), dtype=float)


def inverse_from_triangle(R: Array) -> Array:
    """(R^T R)^-1 (p, p) from a non-singular triangular factor R (p, p)."""
    Rinv = np.linalg.solve(R, np.eye(R.shape[0]))
    out: Array = Rinv @ Rinv.T
    return out
