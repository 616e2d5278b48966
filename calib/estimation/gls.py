"""The efficient estimator: iterated generalised least squares on whitened residuals.

All 36, 42 or 48 parameters (and, with a tracker in its own frame, the two measuring
frames) are solved jointly: the pose noise correlates the six legs' residuals of one pose
(see calib.estimation.problem), so each pose's residual vector is whitened by its 6x6 covariance
C_j, re-evaluated at the current estimate, and a Gauss-Newton step minimises
sum_j r_j^T C_j^-1 r_j. The parameter covariance reported is the inverse Fisher
information at the solution: it attains the Cramer-Rao bound.

With the frames free, twelve directions are not observable (calib.estimation.gauge): every step is
taken in the subspace U of steps that keep the gauge conditions, which are linear, so
the iterates stay exactly in the gauge of the nominal design; the covariance is then
`U (U^T F U)^-1 U^T`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
)
from calib.estimation.gls_large import CHUNK, LARGE, identify_gls_large
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.problem import N_FRAME, Linearisation, linearise, update_frames
from calib.estimation.registration import FRAME_PARAMETER_NAMES, register_frames
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.design import Design, Model, chain_size, check_model, parameter_names
from calib.mechanism.frames import Frames, check_frame
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_test
from calib.statistics.rank import check_rank, gauge_fixed_covariance
from calib.warning_records import WarningRecord

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Estimate:
    """A geometry and, with a tracker in its own frame, its measuring frames."""

    design: Design
    frames: Frames | None = None


def variable_names(model: Model, frames: bool) -> tuple[str, ...]:
    """Names of the unknowns: theta's, then the frame increments (tb_p*, tb_r*, pm_p*, pm_r*)."""
    return parameter_names(model) + (FRAME_PARAMETER_NAMES if frames else ())


def whitened_problem(
    design: Design, measurements: Measurements, noise: PoseNoise, model: Model
) -> tuple[Array, Array, Array]:
    """Residuals r (n, 6) [m], whitened residuals (n, 6), whitened Jacobian (n, 6, model)."""
    lin = linearise(design, measurements, model, noise)
    return lin.residuals, lin.whitened, lin.whitened_jacobian


def _gauge_basis(reference: Design, model: Model, frames: Frames | None) -> Array | None:
    return None if frames is None else allowed_directions(reference, model, N_FRAME)


def gauss_newton(
    reference: Design,
    start: Estimate,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    options: SolverOptions,
    weights: Array | None = None,
) -> tuple[Estimate, Status, tuple[IterationRecord, ...]]:
    """Iterate weighted GLS steps from `start`; optional per-pose weights (n,) in [0, 1].

    `reference` is the nominal design whose gauge the frames-free steps keep (`start`
    must satisfy it: the nominal does, and so does every estimate this returns). Returns
    the estimate, the status and the trace; checks identifiability on the first
    linearisation, naming the lost directions.
    """
    frames = start.frames
    U = _gauge_basis(reference, model, frames)
    P = model + (0 if frames is None else N_FRAME)
    names = variable_names(model, frames is not None)
    rows = None if weights is None else np.repeat(np.sqrt(weights), 6)
    design = start.design
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    lin = linearise(design, measurements, model, noise, frames)
    for it in range(1, options.max_iter + 1):
        w, A = weighted_system(lin, U, P, rows)
        if it == 1:
            check_rank(A, names, "measurements (joint GLS)", U)
        step, step_norm = gauss_newton_step(w, A, U)
        if not np.isfinite(step_norm):
            raise ConvergenceError(
                f"identification diverged at iteration {it}: the step is not finite"
            )
        cost = float(w @ w)
        trace.append(
            IterationRecord(it, float(np.sqrt(np.mean(lin.residuals**2))), step_norm, cost)
        )
        design, frames, lin = _accepted_step(
            design, frames, step, lin, cost, measurements, model, noise, rows, options, it
        )
        if options.stop(step_norm, previous):
            status = Status.CONVERGED
            break
        previous = step_norm
    return Estimate(design, frames), status, tuple(trace)


class Whitened(Protocol):
    """A linearisation's whitened system (calib.estimation.problem.Linearisation, or the
    extended one of calib.estimation.terms_gls)."""

    @property
    def whitened(self) -> Array: ...
    @property
    def whitened_jacobian(self) -> Array: ...


def weighted_system(
    lin: Whitened, U: Array | None, P: int, rows: Array | None
) -> tuple[Array, Array]:
    """Whitened residuals (6n,) and the gauge-reduced Jacobian (6n, P or U's columns),
    times the pose weights `rows` (6n,) when given."""
    w = lin.whitened.reshape(-1)
    A = lin.whitened_jacobian.reshape(-1, P)
    if U is not None:
        A = A @ U
    if rows is None:
        return w, A
    return w * rows, A * rows[:, None]


def gauss_newton_step(w: Array, A: Array, U: Array | None) -> tuple[Array, float]:
    """The Gauss-Newton step minimising |w + A step|^2, in the full parameters (through
    the gauge basis U when given), and its norm; A has full column rank (checked)."""
    # Full column rank is checked by the callers, so QR solves as accurately as lstsq.
    Q, Rf = np.linalg.qr(A)
    step = np.linalg.solve(Rf, -(Q.T @ w))
    if U is not None:
        step = U @ step
    return step, float(np.linalg.norm(step))


# Step halvings before giving up: 2^-30 of a Gauss-Newton step is round-off.
_MAX_HALVINGS = 30


def _accepted_step(
    design: Design,
    frames: Frames | None,
    step: Array,
    current: Linearisation,
    cost: float,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    rows: Array | None,
    options: SolverOptions,
    iteration: int,
) -> tuple[Design, Frames | None, Linearisation]:
    """The full step, or the largest halving of it that does not raise the cost.

    The cost is the one the step minimises: residuals whitened by the current covariance
    (the iteration re-evaluates the covariance after the step). Gauss-Newton takes full
    steps on data that fit; halving only engages when the data are far from the model
    (swapped columns, a wrong nominal), where a full step could leave the domain of the
    design (a negative leg offset, a degenerate pose).
    """
    theta = design.to_theta(model)
    t = 1.0
    last = ""
    for _ in range(_MAX_HALVINGS):
        try:
            trial = design.with_theta(theta + t * step[:model])
            trial_frames = None if frames is None else update_frames(frames, t * step[model:])
            lin = linearise(trial, measurements, model, noise, trial_frames)
            w = np.linalg.solve(current.cholesky, lin.residuals[..., None])[..., 0].reshape(-1)
            if rows is not None:
                w = w * rows
            new_cost = float(w @ w)
        except CalibError as exc:
            last, new_cost = f" ({exc})", np.inf
        # Near the solution round-off makes the cost wobble at the 1e-12 level.
        small = t * float(np.linalg.norm(step)) <= options.xtol
        if np.isfinite(new_cost) and (new_cost <= cost * (1.0 + 1e-9) or small):
            return trial, trial_frames, lin
        t *= 0.5
    raise ConvergenceError(
        f"identification diverged at iteration {iteration}: no fraction of the step reduces "
        f"the residuals{last}; the data do not fit the nominal design (swapped or "
        "mislabelled encoder columns, wrong units, wrong nominal?) or the noise figures "
        "weight them far from their real accuracy (a guessed orientation sigma? try "
        "--noise estimate)"
    )


def regauge(reference: Design, estimate: Estimate) -> Estimate:
    """The estimate in the gauge of `reference` (exact Kabsch; round-off away from the steps')."""
    if estimate.frames is None:
        return estimate
    G, H = gauge_transforms(estimate.design, reference)
    return Estimate(design_in_gauge(estimate.design, G, H), frames_in_gauge(estimate.frames, G, H))


def finish(
    reference: Design,
    estimate: Estimate,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    method: str,
    status: Status,
    trace: tuple[IterationRecord, ...],
    inliers: NDArray[np.intp] | None = None,
    outliers: tuple[int, ...] = (),
    notes: tuple[str, ...] = (),
    warnings: tuple[WarningRecord, ...] = (),
) -> IdentificationResult:
    """The result at `estimate`: covariance = inverse Fisher information over the inlier rows.

    With frames, the covariance is that of the gauge-fixed parameters, U (U^T F U)^-1 U^T.
    """
    frames = estimate.frames
    lin = linearise(estimate.design, measurements, model, noise, frames)
    keep = np.arange(len(measurements)) if inliers is None else inliers
    U = _gauge_basis(reference, model, frames)
    P = model + (0 if frames is None else N_FRAME)
    A = lin.whitened_jacobian[keep].reshape(-1, P)
    names = variable_names(model, frames is not None)
    cov, s = gauge_fixed_covariance(A, names, "measurements", U)
    unknowns = P if U is None else U.shape[1]
    dof = lin.whitened[keep].size - unknowns
    fit = adequacy_test(lin.whitened[keep], unknowns) if dof > 0 else None
    return IdentificationResult(
        design=estimate.design,
        model=model,
        method=method,
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(lin.residuals[keep] ** 2))),
        parameter_std=np.sqrt(np.diag(cov[:model, :model])),
        covariance=cov[:model, :model],
        condition_number=float(s.max() / s.min()),
        residuals=lin.residuals,
        trace=trace,
        outliers=outliers,
        notes=(
            f"weighted by {noise.describe()}",
            "model adequacy: no residual degrees of freedom" if fit is None else fit.describe(),
            *notes,
        ),
        frames=frames,
        frame_covariance=None if frames is None else cov[model:, model:],
        adequacy=fit,
        noise=noise,
        warnings=warnings,
    )


def identify_gls(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    noise: PoseNoise | None = None,
    options: SolverOptions | None = None,
    frame: str = "base",
    chunk: int | None = None,
) -> IdentificationResult:
    """Identify the geometry by iterated generalised least squares (efficient estimator).

    Args:
        nominal: starting geometry (and, with frame "tracker", the gauge reference).
        measurements: n poses with encoder readings.
        model: 36 (joints), 42 (and leg offsets) or 48 (and leg scales).
        noise: the measurement noise the residuals are weighted by (required: without it
            the weighting is undefined; callers decide and report what they assume).
        options: stopping rules.
        frame: "base" (poses of the platform frame in the base frame) or "tracker" (poses
            of a target frame in the tracker's frame: both frames identified too, from a
            closed-form start, calib.estimation.registration).
        chunk: poses per chunk of accumulated normal equations (calib.estimation.gls_large); None:
            chunks from calib.estimation.gls_large.LARGE poses on, the dense QR path below; 0:
            dense.

    Raises IdentifiabilityError when the poses cannot determine some parameter direction
    and CalibError when the noise cannot weight the residuals.
    """
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError(
            "noise: the GLS estimator needs the tracker and encoder noise to weight by"
        )
    noise.require_weighting()
    opts = options or SolverOptions()
    check_distinct_poses(measurements, minimum_poses(model, frame))
    if chunk or (chunk is None and len(measurements) >= LARGE):
        start = start_estimate(nominal, measurements, noise, frame)
        return identify_gls_large(
            nominal, (start.design, start.frames), measurements, model, noise, opts,
            chunk or CHUNK,
        )  # fmt: skip
    estimate, status, trace = solve(nominal, measurements, model, noise, opts, frame)
    return finish(nominal, estimate, measurements, model, noise, "gls", status, trace)


def start_estimate(
    nominal: Design, measurements: Measurements, noise: PoseNoise, frame: str
) -> Estimate:
    """The nominal design and, in the tracker frame, the frames registered to it."""
    if frame == "base":
        return Estimate(nominal)
    frames = register_frames(nominal, measurements, noise).frames
    return Estimate(nominal, frames)


def solve(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    options: SolverOptions,
    frame: str,
    weights: Array | None = None,
) -> tuple[Estimate, Status, tuple[IterationRecord, ...]]:
    """GLS from the nominal (frames registered first in the tracker frame), in the gauge."""
    start = start_estimate(nominal, measurements, noise, frame)
    estimate, status, trace = gauss_newton(
        nominal, start, measurements, model, noise, options, weights
    )
    return regauge(nominal, estimate), status, trace


def minimum_poses(model: Model, frame: str) -> int:
    """Distinct poses needed: each pose gives one equation per chain, so at least the
    per-chain parameter count (the frames add 12 unknowns to 6 equations per pose, less
    the 12 gauge directions, so the count is the same in the tracker frame)."""
    check_frame(frame)
    return chain_size(model)
