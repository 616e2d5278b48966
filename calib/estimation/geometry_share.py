"""The geometry's own uncertainty in a later campaign's residuals (any instrument).

A held-out or re-registered campaign is judged against the noise model, but the geometry
it is evaluated with is itself known only to its std (the result JSON's `parameter_std`,
`target_std`): GeometryShare says how much that adds to the whitened residuals, for the
chi-square test (calib.estimation.validation.holdout_adequacy) and per pose (the
standing-out rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class GeometryShare:
    """What the geometry's own uncertainty adds to a later campaign's whitened residuals.

    First order: the held-out residual is P (e + W dtheta), e white, dtheta ~ (0, S) the
    geometry's error, independent of e (W the whitened residual Jacobian w.r.t. the
    geometry at that geometry, P the projector off the frame columns the registration
    fits; none in the base frame). So chi2 = chi2(dof) + sum_i lambda_i chi2(1), lambda
    the eigenvalues of P W S W^T P, with mean dof + sum(lambda).

    Attributes:
        allowance: 1 + sum(lambda) / dof: the expected chi-square over dof. 1: exact.
        eigenvalues: lambda (the nonzero ones).
        per_pose: (n, d, d) W_j S W_j^T: pose j's whitened residual covariance is at most
            I + per_pose[j] (the frames absorb part of it).
    """

    allowance: float
    eigenvalues: Array
    per_pose: Array | None


EXACT = GeometryShare(1.0, np.zeros(0), None)


# The quantile of the per-parameter information ratios taken as the calibration's (above).
_INFORMATION_QUANTILE = 25.0


def geometry_share(
    whitened_jacobian: Array, variances: Array, frame_columns: Array | None
) -> GeometryShare:
    """GeometryShare from the whitened Jacobian (n, d, P) of the geometry's columns, their
    variances (P,) (the result's std squared) and the whitened frame columns (n, d, u)
    the registration fits (None in the base frame: nothing absorbs anything).

    The result JSON has the std, not the covariance S, and diag(std^2) is no use: the
    geometry's parameters are strongly correlated (a leg offset and its joints along the
    leg: the diagonal overstates the share a hundredfold). So S is estimated as
    (c H)^+, H = (P W)^T (P W) the information of these poses: the calibration's poses
    taken to see the geometry as these do, c the lower quartile of the ratios of diag(H^+)
    to std^2 (the calibration's information over these poses'; the quartile, not the
    median, errs on the large side). An approximation, and equal eigenvalues understate
    the spread of the geometry's share: on simulated clean campaigns identified from 12
    to 50 poses the median matched the full covariance's share within about 20 % but
    failed 2 of 10 held-out campaigns from 12 poses; the quartile failed none.
    """
    n, d, _ = whitened_jacobian.shape
    A = whitened_jacobian.reshape(n * d, -1)
    unknowns = 0
    if frame_columns is not None:
        F = frame_columns.reshape(n * d, -1)
        Q, s, _ = np.linalg.svd(F, full_matrices=False)
        Q = Q[:, s > 1e-10 * s[0]] if s.size and s[0] > 0 else Q[:, :0]
        unknowns = F.shape[1]
        A = A - Q @ (Q.T @ A)
    dof = n * d - unknowns
    if dof <= 0 or not np.all(np.isfinite(A)) or not np.any(variances > 0):
        return EXACT
    ev, V = np.linalg.eigh(A.T @ A)
    keep = ev > 1e-10 * ev[-1] if ev[-1] > 0 else ev > np.inf
    if not keep.any():
        return EXACT
    H_plus = (V[:, keep] / ev[keep]) @ V[:, keep].T
    used = (variances > 0) & (np.diag(H_plus) > 0)
    if not used.any():
        return EXACT
    c = float(np.percentile(np.diag(H_plus)[used] / variances[used], _INFORMATION_QUANTILE))
    S = H_plus / c
    eigenvalues = np.full(int(keep.sum()), 1.0 / c)
    Wj = whitened_jacobian
    per_pose = np.einsum("nip,pq,njq->nij", Wj, S, Wj)
    return GeometryShare(1.0 + float(eigenvalues.sum()) / dof, eigenvalues, per_pose)
