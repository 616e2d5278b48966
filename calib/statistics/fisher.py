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

The bounds are the one core's covariance (calib.estimation.core.finish) on noise-free data
of an observation model (calib.estimation.observation): pose data here, point data by the
same gauge-fixed inverse of the point model's information (point_cramer_rao_bound).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.estimation.observation import ObservationModel
from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import Estimate, linearise
from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, residual_jacobian
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, PointNoise
from calib.observations.poses import Measurements
from calib.statistics.rank import gauge_fixed_covariance
from calib.statistics.whiten import inverse_from_whitened, whitening

__all__ = [
    "covariance_from_inverse_jacobian",
    "cramer_rao_bound",
    "fisher_information",
    "gauge_fixed_bound",
    "inverse_from_whitened",
    "ols_covariance",
    "point_cramer_rao_bound",
    "point_information_blocks",
    "residual_covariance",
    "whitened_system",
    "whitening",
]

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


def whitened_system(
    design: Design,
    p: ArrayLike,
    R: ArrayLike,
    noise: PoseNoise,
    model: Model = 36,
    frames: Frames | None = None,
) -> Array:
    """Whitened residual Jacobian L_j^-1 dr_j/dx stacked to (6n, P) at true poses.

    p (n, 3) [m], R (n, 3, 3): platform poses in the base frame; the displacements are the
    design's inverse kinematics there. With `frames` the tracker measures in its own
    frame and the 12 frame parameters follow theta (P = model + 12; calib.estimation.problem).
    """
    check_model(model)
    noise.require_weighting()
    m = _noise_free_measurements(design, p, R, frames)
    lin = linearise(design, m, model, noise, frames)
    return lin.whitened_jacobian.reshape(-1, lin.whitened_jacobian.shape[-1])


def _noise_free_measurements(
    design: Design, p: ArrayLike, R: ArrayLike, frames: Frames | None
) -> Measurements:
    p_arr, R_arr = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
    q = inverse_kinematics(design, p_arr, R_arr)
    if frames is not None:
        p_arr, R_arr = platform_in_tracker(frames, p_arr, R_arr)
    return Measurements(p_arr, matrix_to_quat(R_arr), q)


def fisher_information(
    design: Design,
    p: ArrayLike,
    R: ArrayLike,
    noise: PoseNoise,
    model: Model = 36,
    frames: Frames | None = None,
) -> Array:
    """F = sum_j J_j^T C_j^-1 J_j (P, P) [SI^-2] at poses (n, 3), (n, 3, 3); see whitened_system."""
    W = whitened_system(design, p, R, noise, model, frames)
    F: Array = W.T @ W
    return F


def cramer_rao_bound(
    design: Design,
    p: ArrayLike,
    R: ArrayLike,
    noise: PoseNoise,
    model: Model = 36,
    frames: Frames | None = None,
    reference: Design | None = None,
) -> Array:
    """The Cramer-Rao bound (model, model) [SI^2] of theta at the design and true poses.

    Without frames it is F^-1. With frames (identified jointly) it is the bound of the
    gauge-fixed parameters, `U (U^T F U)^-1 U^T` restricted to theta, with U the steps
    that keep the gauge of `reference` (the nominal design; default `design` itself).
    Raises IdentifiabilityError naming the parameter directions the poses cannot determine.
    """
    check_model(model)
    noise.require_weighting()
    m = _noise_free_measurements(design, p, R, frames)
    obs = PoseObservations(
        design if reference is None else reference, m, model, noise, tracker=frames is not None,
        source="Fisher information",
    )  # fmt: skip
    return gauge_fixed_bound(obs, Estimate(design, frames))


def gauge_fixed_bound(obs: ObservationModel[Any, Any], estimate: Any) -> Array:
    """The bound (model, model) [SI^2] of the gauge-fixed theta of any observation model
    at `estimate`: theta's block of `U (U^T F U)^-1 U^T` (F^-1 without a gauge). Raises
    IdentifiabilityError naming the directions the data cannot determine."""
    W = obs.linearise(estimate).whitened_jacobian
    full, _ = gauge_fixed_covariance(
        W.reshape(-1, W.shape[-1]), obs.names, obs.source, obs.gauge_basis()
    )
    out: Array = full[: obs.model, : obs.model]
    return out


def _point_observations(
    design: Design,
    targets: ArrayLike,
    p: ArrayLike,
    R: ArrayLike,
    noise: PointNoise,
    model: Model,
    base_in_tracker: Transform | None,
    reference: Design | None = None,
) -> tuple[PointObservations, PointEstimate]:
    """The point model on noise-free points at true poses (n, 3), (n, 3, 3) [base frame],
    the design's inverse kinematics as the encoder readings, and the true estimate."""
    check_model(model)
    c = np.asarray(targets, dtype=float)
    p_arr, R_arr = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
    q = inverse_kinematics(design, p_arr, R_arr)
    tb = Transform.identity() if base_in_tracker is None else base_in_tracker
    y = (np.einsum("nab,kb->nka", R_arr, c) + p_arr[:, None, :]) @ tb.rotation.T + tb.position
    obs = PointObservations(
        design if reference is None else reference, PointMeasurements(y, q), model, noise, c,
        base_in_tracker is not None, "point Fisher information", poses=(p_arr, R_arr),
    )  # fmt: skip
    return obs, PointEstimate(design, base_in_tracker, c)


def point_information_blocks(
    design: Design,
    targets: ArrayLike,
    p: ArrayLike,
    R: ArrayLike,
    noise: PointNoise,
    model: Model = 36,
    base_in_tracker: Transform | None = None,
) -> Array:
    """Per-pose whitened Jacobians (n, 3m, P) of point data at true poses (n, 3), (n, 3, 3)
    [base frame] over theta, base_in_tracker (tracker frame) and the targets (m, 3) [m].

    Sum of `B_j^T B_j` over poses is the Fisher information; planners add them pose by pose.
    """
    obs, estimate = _point_observations(design, targets, p, R, noise, model, base_in_tracker)
    return obs.linearise(estimate).whitened_jacobian


def point_cramer_rao_bound(
    design: Design,
    targets: ArrayLike,
    p: ArrayLike,
    R: ArrayLike,
    noise: PointNoise,
    model: Model = 36,
    base_in_tracker: Transform | None = None,
    reference: Design | None = None,
) -> Array:
    """The bound (model, model) [SI^2] of the gauge-fixed theta from point data
    (gauge_fixed_bound; `reference`: the nominal whose gauge is kept, default `design`)."""
    obs, estimate = _point_observations(
        design, targets, p, R, noise, model, base_in_tracker, reference
    )
    return gauge_fixed_bound(obs, estimate)


def ols_covariance(
    design: Design,
    p: ArrayLike,
    R: ArrayLike,
    noise: PoseNoise,
    model: Model = 36,
    q: ArrayLike | None = None,
) -> Array:
    """True covariance (model, model) [m^2] of unweighted least squares (the paper's method).

    The per-chain problems together are one least-squares problem whose normal matrix is
    block diagonal, so their joint covariance is the sandwich
    `(J^T J)^-1 (sum_j J_j^T C_j J_j) (J^T J)^-1`, cross-chain terms included. q (n, 6) [m]:
    the encoder readings at the poses, which model 48's leg-scale columns need (default:
    the design's inverse kinematics there); encoder noise enters as `s_i e_q`.
    """
    check_model(model)
    p_arr, R_arr = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
    q_arr = inverse_kinematics(design, p_arr, R_arr) if q is None else np.asarray(q, dtype=float)
    J = residual_jacobian(design, p_arr, R_arr, model, q_arr)
    C = residual_covariance(design, p_arr, R_arr, noise)
    C += noise.sigma_encoder**2 * np.diag(design.leg_scales**2 - 1.0)[None]
    A = np.linalg.inv(np.einsum("nik,nil->kl", J, J))
    meat = np.einsum("nik,nij,njl->kl", J, C, J)
    out: Array = A @ meat @ A
    return out
