"""Identification from point measurements (laser tracker reflectors), by output error.

GLS on the forward problem of calib.estimation.point_problem: the geometry (36/42/48), the tracker's
frame and the target positions, jointly, in the DESIGN.md gauge (the Kabsch conditions on
a_i and b_i; targets move with the platform frame, the tracker with the base frame).

Start without a guess from the user: the poses by nominal forward kinematics, the
targets from the geometry JSON's nominal `targets`, then `base_in_tracker` and the
targets by alternating a Kabsch fit of the predicted to the measured points (the frame)
with the linear least-squares targets given the frame. Gauss-Newton then refines all.

Minimum poses: each pose gives 3m equations for P - g identifiable unknowns (P =
model + 6 + 3m in the tracker frame, g = 12 gauge directions; model + 3m and g = 6 in the
base frame), so at least ceil((P - g) / (3m)) distinct poses; fewer are refused with that
number. The orientation of each pose comes from the legs, not from the targets, so even
one target, or collinear targets, determine the parameters given enough poses.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError, IdentifiabilityError, InputError
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    gauge_transforms,
    kabsch,
    poses_in_gauge,
)
from calib.estimation.paper import SolverOptions
from calib.estimation.point_problem import (
    N_TRACKER,
    PointEstimate,
    PointLinearisation,
    n_unknowns,
    point_linearise,
    update_point_estimate,
)
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, check_model, parameter_names
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, Transform, check_frame
from calib.observations.points import PointMeasurements, PointNoise
from calib.statistics.adequacy import adequacy_test
from calib.statistics.rank import check_rank, gauge_fixed_covariance

Array = NDArray[np.float64]
_START_ROUNDS = 20
_MAX_HALVINGS = 30


def minimum_point_poses(model: Model, n_targets: int, frame: str) -> int:
    """Distinct poses needed for `n_targets` targets (module docstring)."""
    check_model(model)
    check_frame(frame)
    tracker = frame == "tracker"
    identifiable = n_unknowns(model, n_targets, tracker) - (12 if tracker else 6)
    return math.ceil(identifiable / (3 * n_targets))


def point_names(model: Model, n_targets: int, tracker: bool) -> tuple[str, ...]:
    """Unknown names: theta's, tb_p*, tb_r*, then c1x ... cmz."""
    names = parameter_names(model)
    if tracker:
        names += tuple(f"tb_{part}{c}" for part in "pr" for c in "xyz")
    return names + tuple(f"c{k}{c}" for k in range(1, n_targets + 1) for c in "xyz")


def start_estimate(
    nominal: Design, targets: Array, m: PointMeasurements, frame: str, source: str
) -> PointEstimate:
    """Nominal geometry, and the frame and targets by alternating Kabsch and least squares."""
    if frame == "base":
        return PointEstimate(nominal, None, targets.copy())
    fk = forward_kinematics(nominal, m.encoders)
    if not np.all(fk.ok):
        row = int(np.flatnonzero(~fk.ok)[0])
        raise IdentifiabilityError(
            f"{source}: line {csv_line(row)}: forward kinematics of the nominal design fails "
            "(wrong encoder units or columns?)"
        )
    p, R = fk.positions, fk.rotations
    c = targets.copy()
    y = m.points
    tb = Transform.identity()
    for _ in range(_START_ROUNDS):
        world = np.einsum("nab,kb->nka", R, c) + p[:, None, :]
        tb = kabsch(world.reshape(-1, 3), y.reshape(-1, 3))
        # c_k = mean_j R_j^T (R_tb^T (y_jk - p_tb) - p_j): the least-squares targets.
        local = (y - tb.position) @ tb.rotation
        moved = np.einsum("nba,nkb->ka", R, local - p[:, None, :]) / len(m)
        change = float(np.abs(moved - c).max())
        c = moved
        # Gauss-Newton takes it from here: a start within 1e-6 of the radius is plenty.
        if change <= 1e-6 * float(np.max(np.abs(nominal.platform_joints))):
            break
    return PointEstimate(nominal, tb, c)


# The start sits within the nominal FK errors (a few mm) of the points; a misfit above
# this fraction of the platform radius is a unit (mm vs m), frame or target mistake.
PLAUSIBLE_START_MISFIT = 0.1


def check_start_fits(
    nominal: Design,
    start: PointEstimate,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    frame: str,
    source: str,
) -> None:
    """Raise InputError when the closed-form start does not come near the measured points."""
    lin = point_linearise(start.design, start.targets, start.base_in_tracker, m, model, noise)
    check_point_misfit(nominal, lin.residuals, frame, source, "the nominal design", " at the start")


def check_point_misfit(
    design: Design, residuals: Array, frame: str, source: str, what: str, when: str = ""
) -> None:
    """InputError when point residuals (n, 3m) [m] of `design` (`what` names it) exceed
    PLAUSIBLE_START_MISFIT of its platform radius: no geometry is that far off, the points
    are in another unit or frame, or the targets are wrong."""
    rms = float(np.sqrt(np.mean(residuals**2)))
    radius = float(np.mean(np.linalg.norm(design.platform_joints, axis=1)))
    if rms > PLAUSIBLE_START_MISFIT * radius:
        hint = "wrong units (mm vs m?), wrong targets"
        if frame == "base":
            hint += ", or points in the tracker's frame (--frame tracker)"
        raise InputError(
            f"{source}: the points miss {what} by {rms * 1e3:.4g} mm RMS{when} (more than "
            f"{PLAUSIBLE_START_MISFIT:.0%} of the platform radius): {hint}?"
        )


def gauge_basis(nominal: Design, model: Model, k: int, tracker: bool) -> Array:
    extra = n_unknowns(model, k, tracker) - model
    return allowed_directions(nominal, model, extra, base=tracker)


def _cost_with(L: Array, lin: PointLinearisation, rows: Array | None) -> float:
    w = np.linalg.solve(L, lin.residuals[..., None])[..., 0].reshape(-1)
    if rows is not None:
        w = w * rows
    return float(w @ w)


def gauss_newton_points(
    nominal: Design,
    start: PointEstimate,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    options: SolverOptions,
    weights: Array | None = None,
    basis: Array | None = None,
) -> tuple[PointEstimate, Status, tuple[IterationRecord, ...], PointLinearisation]:
    """GLS steps in the gauge subspace, halved when a full step raises the cost.

    `weights` (n,) in [0, 1] down-weight poses (robust reweighting). `basis` (P, p)
    replaces the gauge subspace (registration: only base_in_tracker moves)."""
    rows = None if weights is None else np.repeat(np.sqrt(weights), 3 * m.n_targets)
    tracker = start.base_in_tracker is not None
    k = m.n_targets
    U = gauge_basis(nominal, model, k, tracker) if basis is None else basis
    names = point_names(model, k, tracker)
    estimate = start
    lin = point_linearise(
        estimate.design, estimate.targets, estimate.base_in_tracker, m, model, noise
    )
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    for it in range(1, options.max_iter + 1):
        A = lin.whitened_jacobian.reshape(-1, U.shape[0]) @ U
        w = lin.whitened.reshape(-1)
        if rows is not None:
            A, w = A * rows[:, None], w * rows
        if it == 1:
            check_rank(A, names, "point measurements", U)
        Q, Rf = np.linalg.qr(A)
        step = U @ np.linalg.solve(Rf, -(Q.T @ w))
        norm = float(np.linalg.norm(step))
        cost = float(w @ w)
        trace.append(IterationRecord(it, float(np.sqrt(np.mean(lin.residuals**2))), norm, cost))
        estimate, lin = _accept(estimate, lin, step, cost, m, model, noise, options, it, rows)
        if options.stop(norm, previous):
            status = Status.CONVERGED
            break
        previous = norm
    return estimate, status, tuple(trace), lin


def _accept(
    estimate: PointEstimate,
    lin: PointLinearisation,
    step: Array,
    cost: float,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    options: SolverOptions,
    iteration: int,
    rows: Array | None,
) -> tuple[PointEstimate, PointLinearisation]:
    t = 1.0
    last = ""
    for _ in range(_MAX_HALVINGS):
        try:
            trial = update_point_estimate(estimate, model, t * step)
            new = point_linearise(
                trial.design, trial.targets, trial.base_in_tracker, m, model, noise,
                (lin.positions, lin.rotations),
            )  # fmt: skip
            new_cost = _cost_with(lin.cholesky, new, rows)
        except CalibError as exc:
            last, new_cost = f" ({exc})", np.inf
        small = t * float(np.linalg.norm(step)) <= options.xtol
        if np.isfinite(new_cost) and (new_cost <= cost * (1.0 + 1e-9) or small):
            return trial, new
        t *= 0.5
    raise ConvergenceError(
        f"point identification diverged at iteration {iteration}: no fraction of the step "
        f"reduces the residuals{last}; the data do not fit the nominal design and targets"
    )


def identify_points(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model = 36,
    noise: PointNoise | None = None,
    frame: str = "tracker",
    options: SolverOptions | None = None,
    source: str = "point measurements",
    weights: Array | None = None,
) -> IdentificationResult:
    """Identify geometry, base_in_tracker and targets from points (module docstring).

    Args:
        nominal: starting geometry and gauge reference.
        targets: (m, 3) nominal target positions in the platform frame [m].
        m: the point measurements (m targets per pose).
        noise: point and encoder noise to weight by (required).
        frame: "tracker" (points in the tracker's frame) or "base".

    The result's `targets` are the identified ones, `frames.base_in_tracker` the frame
    (identity in the base frame), and `parameter_std` that of the gauge-fixed theta.
    """
    point_noise, c0 = _checked_inputs(targets, m, model, noise, frame, source)
    opts = options or SolverOptions()
    start = start_estimate(nominal, c0, m, frame, source)
    check_start_fits(nominal, start, m, model, point_noise, frame, source)
    estimate, status, trace, lin = gauss_newton_points(
        nominal, start, m, model, point_noise, opts, weights
    )
    return _in_gauge_result(nominal, estimate, status, trace, lin, m, model, point_noise, source)


def _checked_inputs(
    targets: Array,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise | None,
    frame: str,
    source: str,
) -> tuple[PointNoise, Array]:
    """The noise (one that can weight) and the nominal targets (m, 3) [m], checked against
    the measurements, with enough distinct poses for the model (one-line errors)."""
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError("noise: identification from points needs the point and encoder noise")
    noise.require_weighting()
    c0 = np.asarray(targets, dtype=float)
    if c0.shape != (m.n_targets, 3):
        raise CalibError(
            f"targets: the measurements have {m.n_targets} target(s) but the geometry JSON "
            f"gives {c0.shape[0] if c0.ndim == 2 else 'no'} nominal target(s); give one "
            "[x, y, z] per measured target under 'targets'"
        )
    need = minimum_point_poses(model, m.n_targets, frame)
    distinct = np.unique(np.round(m.encoders, 12), axis=0).shape[0]
    if distinct < need:
        raise IdentifiabilityError(
            f"{source}: {distinct} distinct pose(s) cannot identify model {model} with "
            f"{m.n_targets} target(s) in the {frame} frame; measure at least {need} distinct poses"
        )
    return noise, c0


def _in_gauge_result(
    nominal: Design,
    estimate: PointEstimate,
    status: Status,
    trace: tuple[IterationRecord, ...],
    lin: PointLinearisation,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    source: str,
) -> IdentificationResult:
    """The result in the nominal's gauge: geometry, frame and targets moved there, the
    gauge-fixed covariance, the adequacy test."""
    tracker = estimate.base_in_tracker is not None
    G, H = gauge_transforms(estimate.design, nominal)
    if not tracker:
        G = Transform.identity()
    design = design_in_gauge(estimate.design, G, H)
    tb = None if estimate.base_in_tracker is None else estimate.base_in_tracker.compose(G.inverse())
    c = H.apply(estimate.targets)
    # The gauge change moves every pose by (G, H): a warm start for the forward kinematics.
    lin = point_linearise(
        design, c, tb, m, model, noise, poses_in_gauge(lin.positions, lin.rotations, G, H)
    )
    U = gauge_basis(nominal, model, m.n_targets, tracker)
    W = lin.whitened_jacobian.reshape(-1, U.shape[0])
    cov, s = gauge_fixed_covariance(W, point_names(model, m.n_targets, tracker), source, U)
    w = lin.whitened.reshape(-1)
    fit = adequacy_test(w, U.shape[1]) if w.size > U.shape[1] else None
    frames = None if tb is None else Frames(tb, Transform.identity())
    return IdentificationResult(
        design=design,
        model=model,
        method="gls",
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(lin.residuals**2))),
        parameter_std=np.sqrt(np.diag(cov[:model, :model])),
        covariance=cov[:model, :model],
        condition_number=float(s.max() / s.min()),
        residuals=lin.residuals,
        trace=trace,
        notes=(
            f"point measurements: {m.n_targets} target(s), weighted by {noise.describe()}",
            "model adequacy: no residual degrees of freedom" if fit is None else fit.describe(),
        ),
        frames=frames,
        frame_covariance=None
        if tb is None
        else cov[model : model + N_TRACKER, model : model + N_TRACKER],
        adequacy=fit,
        targets=c,
        target_std=np.sqrt(np.diag(cov[-3 * m.n_targets :, -3 * m.n_targets :])).reshape(-1, 3),
    )
