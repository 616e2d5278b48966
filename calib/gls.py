"""The efficient estimator: iterated generalised least squares on whitened residuals.

All 36 (or 42) parameters are solved jointly: the pose noise correlates the six legs'
residuals of one pose (see calib.fisher), so each pose's residual vector is whitened by
its 6x6 covariance C_j, re-evaluated at the current estimate (at the measured pose), and
a Gauss-Newton step minimises sum_j r_j^T C_j^-1 r_j. The parameter covariance reported
is the inverse Fisher information at the solution: it attains the Cramer-Rao bound.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.fisher import covariance_from_inverse_jacobian, inverse_from_whitened, whitening
from calib.geometry import N_LEGS, Design, Model, check_model, parameter_names
from calib.identifiability import check_rank
from calib.identify import SolverOptions, check_distinct_poses
from calib.kinematics import cross3, platform_joints_in_base, vector_norms
from calib.measurements import Measurements
from calib.noise import PoseNoise
from calib.result import IdentificationResult, IterationRecord

Array = NDArray[np.float64]


def whitened_problem(
    design: Design,
    measurements: Measurements,
    noise: PoseNoise,
    model: Model,
    rotations: Array | None = None,
) -> tuple[Array, Array, Array]:
    """Residuals r (n, 6) [m], whitened residuals (n, 6) and whitened Jacobian (n, 6, model).

    `rotations` (n, 3, 3) of the measured quaternions may be passed to skip recomputing
    them each iteration. The leg vectors are formed once for the residual, both Jacobians
    and the covariance. Leg i's Jacobian row is non-zero in its own chain only, so
    L^-1 J_theta is the outer product of column i of L^-1 with that row, chain by chain.
    """
    p, q = measurements.positions, measurements.encoders
    R = measurements.rotations if rotations is None else rotations
    Ra = platform_joints_in_base(design, R)
    legs = Ra - design.base_joints[None]
    legs += p[:, None, :]
    lengths = vector_norms(legs)
    r: Array = q - (lengths - design.leg_offsets[None, :])
    u = legs / lengths[..., None]
    Jx = np.concatenate([u, cross3(Ra, u)], axis=-1)
    L = whitening(covariance_from_inverse_jacobian(Jx, noise))
    Linv = np.linalg.inv(L)  # (n, 6, 6) lower triangular
    w: Array = np.einsum("nij,nj->ni", Linv, r)
    blocks = np.concatenate([-(u @ R), u], axis=-1)  # (n, 6, 6): dr_i / d(a_i, b_i)
    n = len(measurements)
    W = np.zeros((n, N_LEGS, model))
    W[..., :36] = (Linv[..., None] * blocks[:, None, :, :]).reshape(n, N_LEGS, 36)
    if model == 42:
        W[..., 36:] = Linv  # dr_i / dL0_i = 1
    return r, w, W


def gauss_newton(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    options: SolverOptions,
    weights: Array | None = None,
) -> tuple[Design, str, tuple[IterationRecord, ...]]:
    """Iterate weighted GLS steps from `nominal`; optional per-pose weights (n,) in [0, 1].

    Returns the estimate, the status and the trace. Checks identifiability on the first
    linearisation, naming the lost parameter directions.
    """
    names = parameter_names(model)
    sqrt_w = None if weights is None else np.sqrt(weights)[:, None]
    design = nominal
    theta = nominal.to_theta(model)
    trace: list[IterationRecord] = []
    status = "max_iterations"
    R = measurements.rotations
    for it in range(1, options.max_iter + 1):
        r, w, W = whitened_problem(design, measurements, noise, model, R)
        if sqrt_w is not None:
            w = w * sqrt_w
            W = W * sqrt_w[..., None]
        A = W.reshape(-1, model)
        if it == 1:
            check_rank(A, names, "measurements (joint GLS)")
        # Full column rank is checked above, so QR solves the step as accurately as lstsq.
        Q, Rf = np.linalg.qr(A)
        step = np.linalg.solve(Rf, -(Q.T @ w.reshape(-1)))
        step_norm = float(np.linalg.norm(step))
        trace.append(
            IterationRecord(it, float(np.sqrt(np.mean(r**2))), step_norm, float(np.sum(w**2)))
        )
        theta = theta + step
        design = design.with_theta(theta)
        if step_norm <= options.xtol:
            status = "converged"
            break
    return design, status, tuple(trace)


def finish(
    design: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    method: str,
    status: str,
    trace: tuple[IterationRecord, ...],
    inliers: NDArray[np.intp] | None = None,
    outliers: tuple[int, ...] = (),
    notes: tuple[str, ...] = (),
) -> IdentificationResult:
    """The result at `design`: covariance = inverse Fisher information over the inlier rows."""
    r, w, W = whitened_problem(design, measurements, noise, model)
    keep = np.arange(len(measurements)) if inliers is None else inliers
    A = W[keep].reshape(-1, model)
    s = check_rank(A, parameter_names(model), "measurements (joint GLS)")
    cov = inverse_from_whitened(A)
    chi2 = float(np.sum(w[keep] ** 2))
    dof = A.shape[0] - model
    fit = f"chi-square {chi2:.4g} on {dof} degrees of freedom"
    if dof > 0:
        fit += f" (reduced {chi2 / dof:.3g}; near 1 when the assumed noise is right)"
    return IdentificationResult(
        design=design,
        model=model,
        method=method,
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(r[keep] ** 2))),
        parameter_std=np.sqrt(np.diag(cov)),
        covariance=cov,
        condition_number=float(s.max() / s.min()),
        residuals=r,
        trace=trace,
        outliers=outliers,
        notes=(f"weighted by {noise.describe()}", fit, *notes),
    )


def identify_gls(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    noise: PoseNoise | None = None,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """Identify the geometry by iterated generalised least squares (efficient estimator).

    Args:
        nominal: starting geometry.
        measurements: n poses with encoder readings.
        model: 36 (joints) or 42 (joints and leg offsets).
        noise: the measurement noise the residuals are weighted by (required: without it
            the weighting is undefined; callers decide and report what they assume).
        options: stopping rules.

    Raises IdentifiabilityError when the poses cannot determine some parameter direction
    and CalibError when the noise cannot weight the residuals.
    """
    check_model(model)
    if noise is None:
        raise CalibError(
            "noise: the GLS estimator needs the tracker and encoder noise to weight by"
        )
    noise.require_weighting()
    opts = options or SolverOptions()
    check_distinct_poses(measurements, 7 if model == 42 else 6)
    design, status, trace = gauss_newton(nominal, measurements, model, noise, opts)
    return finish(design, measurements, model, noise, "gls", status, trace)
