"""Fisher information and Cramer-Rao bound of the geometric parameters.

Noise sits on the measured pose: with `x_meas = x + dx`, `dx ~ N(0, Sigma_pose)`, and the
encoder noise `e_q ~ N(0, sigma_q^2 I)`, the inverse-kinematic residual of pose j is to
first order `r_j = -J_x,j dx_j + e_q,j`, so

    C_j = cov(r_j) = J_x,j Sigma_pose J_x,j^T + sigma_q^2 I6          (6, 6) [m^2]

and the residuals of one pose are correlated across legs. The Fisher information of theta
is `F = sum_j J_theta,j^T C_j^-1 J_theta,j` and `F^-1` is the Cramer-Rao bound. It equals
the information of the full errors-in-variables problem (poses as nuisance parameters,
eliminated by a Schur complement; Woodbury turns it into this form), so nothing is lost
by working with the residual.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import IdentifiabilityError
from calib.geometry import Design, Model, check_model, parameter_names
from calib.identifiability import check_rank
from calib.kinematics import inverse_jacobian, residual_jacobian
from calib.noise import PoseNoise

Array = NDArray[np.float64]


def residual_covariance(design: Design, p: ArrayLike, R: ArrayLike, noise: PoseNoise) -> Array:
    """C_j = J_x Sigma_pose J_x^T + sigma_q^2 I (n, 6, 6) [m^2] at poses p (n, 3), R (n, 3, 3)."""
    return covariance_from_inverse_jacobian(inverse_jacobian(design, p, R), noise)


def covariance_from_inverse_jacobian(Jx: Array, noise: PoseNoise) -> Array:
    """C_j (n, 6, 6) [m^2] from inverse Jacobians J_x (n, 6, 6) (rows [u_i, R a_i x u_i]).

    Sigma_pose is diagonal (sp^2 on dp, sr^2 on dphi), so C = sp^2 U U^T + sr^2 W W^T
    + sq^2 I with U, W the two column blocks of J_x.
    """
    U, W = Jx[..., :3], Jx[..., 3:]
    C: Array = noise.sigma_position**2 * (U @ np.swapaxes(U, -1, -2))
    C += noise.sigma_rotation**2 * (W @ np.swapaxes(W, -1, -2))
    C += noise.sigma_encoder**2 * np.eye(6)[None]
    return C


def whitening(C: Array, rows: ArrayLike | None = None) -> Array:
    """Lower Cholesky factors L_j (n, 6, 6) with L_j L_j^T = C_j; L^-1 r is white.

    Raises IdentifiabilityError naming the first pose (index into `rows` when given) where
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
                f"pose {row}: residual covariance is not positive definite (smallest "
                f"eigenvalue {eig.min():.3g} m^2): the noise model gives no weight there"
            )
    raise IdentifiabilityError("residual covariance: Cholesky factorisation failed")


def whitened_system(
    design: Design,
    p: ArrayLike,
    R: ArrayLike,
    noise: PoseNoise,
    model: Model = 36,
) -> Array:
    """Whitened residual Jacobian L_j^-1 J_theta,j stacked to (6n, model) [dimensionless/m]."""
    check_model(model)
    noise.require_weighting()
    J = residual_jacobian(design, p, R, model)
    L = whitening(residual_covariance(design, p, R, noise))
    W = np.asarray(np.linalg.solve(L, J), dtype=float).reshape(-1, model)
    return W


def fisher_information(
    design: Design, p: ArrayLike, R: ArrayLike, noise: PoseNoise, model: Model = 36
) -> Array:
    """F = sum_j J_theta,j^T C_j^-1 J_theta,j (model, model) [1/m^2] at poses (n, 3), (n, 3, 3)."""
    W = whitened_system(design, p, R, noise, model)
    F: Array = W.T @ W
    return F


def cramer_rao_bound(
    design: Design, p: ArrayLike, R: ArrayLike, noise: PoseNoise, model: Model = 36
) -> Array:
    """The Cramer-Rao bound F^-1 (model, model) [m^2] of theta at the design and true poses.

    Raises IdentifiabilityError naming the parameter directions the poses cannot determine.
    """
    W = whitened_system(design, p, R, noise, model)
    check_rank(W, parameter_names(model), "Fisher information")
    return inverse_from_whitened(W)


def inverse_from_whitened(W: Array) -> Array:
    """(W^T W)^-1 (p, p) from a full-rank whitened Jacobian W (m, p), via QR for accuracy."""
    Rq = np.asarray(np.linalg.qr(W, mode="r"), dtype=float)
    Rinv = np.linalg.solve(Rq, np.eye(Rq.shape[0]))
    out: Array = Rinv @ Rinv.T
    return out


def ols_covariance(
    design: Design, p: ArrayLike, R: ArrayLike, noise: PoseNoise, model: Model = 36
) -> Array:
    """True covariance (model, model) [m^2] of unweighted least squares (the paper's method).

    The per-chain problems together are one least-squares problem whose normal matrix is
    block diagonal, so their joint covariance is the sandwich
    `(J^T J)^-1 (sum_j J_j^T C_j J_j) (J^T J)^-1`, cross-chain terms included.
    """
    check_model(model)
    J = residual_jacobian(design, p, R, model)
    C = residual_covariance(design, p, R, noise)
    A = np.linalg.inv(np.einsum("nik,nil->kl", J, J))
    meat = np.einsum("nik,nij,njl->kl", J, C, J)
    out: Array = A @ meat @ A
    return out
