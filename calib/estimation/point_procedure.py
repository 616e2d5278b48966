"""What `python -m calib identify` does with a point CSV (calib.estimation.procedure's point twin).

The noise to weight by (options, else the sidecar's "point_noise", else an assumed laser
tracker with the std then scaled by the a-posteriori variance factor, or estimated from
the residuals), the identification (calib.estimation.point_identify), outlier rejection for
`gls-robust` (a pose whose squared Mahalanobis residual, chi-square with 3m degrees of
freedom, stands out from the others'), the adequacy warning and the guards.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from calib.errors import CalibError, ConvergenceError, InputError
from calib.estimation.honest import adequacy_warning, scale_by_variance_factor, variance_factor_note
from calib.estimation.methods import POINT_METHODS
from calib.estimation.noise_source import NoiseChoice, choice_kind
from calib.estimation.point_identify import gauge_basis, identify_points
from calib.estimation.point_problem import point_linearise
from calib.estimation.result import IdentificationResult, Status
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, check_model, parameter_names
from calib.observations.noise import PoseNoise, check_plausible
from calib.observations.plausibility import far_joint_warnings, stroke_warnings
from calib.observations.points import PointMeasurements, PointNoise, point_noise_from_metadata
from calib.statistics.adequacy import too_small_warnings
from calib.statistics.noise_estimate import alternate
from calib.statistics.rank import check_determined
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]
# A laser tracker of the class the bench simulates (bench.sim.sensors); encoders exact.
ASSUMED_POINT_NOISE = PointNoise(sigma_point=10e-6, distance_coefficient=0.0, sigma_encoder=0.0)
_FALSE_ALARM = 0.01  # per data set, as calib.estimation.robust
_LARGE_EVERYWHERE = 4.0
_MAX_OUTLIER_FRACTION = 0.25
_VCE_START = PointNoise(10e-6, 0.0, 1e-6)
_HUBER_ROUNDS = 3


# What a point campaign weights by (calib.estimation.noise_source.NoiseChoice).
PointNoiseChoice = NoiseChoice[PointNoise]


def resolve_point_noise(
    m: PointMeasurements,
    source: str,
    sigma_point: float | None = None,
    sigma_rotation: float | None = None,
    sigma_encoder: float | None = None,
    estimate: bool = False,
) -> PointNoiseChoice:
    """Options, else metadata, else ASSUMED_POINT_NOISE (stated); or estimate."""
    if sigma_rotation is not None:
        raise CalibError(
            "noise options: --noise-rot does not apply to point measurements (a reflector "
            "has no orientation); give --noise-pos (per coordinate) and --noise-enc"
        )
    if estimate:
        if sigma_point is not None or sigma_encoder is not None:
            raise CalibError("noise options: --noise estimate estimates every sigma")
        return PointNoiseChoice(
            _VCE_START, "noise estimated from the residuals", estimate=True, kind="estimated"
        )
    recorded = point_noise_from_metadata(m.metadata, source)
    if recorded is not None and not recorded.can_weight and sigma_point is None:
        # A noise-free (bench) campaign: any positive weighting solves it exactly.
        return PointNoiseChoice(
            ASSUMED_POINT_NOISE,
            f"recorded noise ({recorded.describe()}) cannot weight the points; assumed "
            f"{ASSUMED_POINT_NOISE.describe()} instead (any positive weighting solves "
            "noise-free data exactly)",
            kind="assumed",
        )
    base = ASSUMED_POINT_NOISE if recorded is None else recorded
    noise = PointNoise(
        base.sigma_point if sigma_point is None else sigma_point,
        base.distance_coefficient,
        base.sigma_encoder if sigma_encoder is None else sigma_encoder,
    )
    noise.require_weighting()
    names = {
        "sigma_position": "--noise-pos"
        if sigma_point is not None
        else f"{source}: point_noise.sigma_point",
        "sigma_encoder": "--noise-enc"
        if sigma_encoder is not None
        else f"{source}: point_noise.sigma_encoder",
    }
    as_pose = PoseNoise(noise.sigma_point, 0.0, noise.sigma_encoder)  # the same bounds
    check_plausible(as_pose, m.points[:, 0], m.encoders, names)  # one target's motion
    given = sigma_point is not None or sigma_encoder is not None
    if recorded is None and not given:
        return PointNoiseChoice(
            noise, f"noise not given, assumed {noise.describe()}", assumed=True, kind="assumed"
        )
    origin = (
        "options"
        if given and recorded is None
        else "metadata"
        if not given
        else "options and metadata"
    )
    kind = "given" if given else "sidecar"
    return PointNoiseChoice(noise, f"noise from {origin}: {noise.describe()}", kind=kind)


def identify_point_measurements(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model,
    method: str,
    noise: PointNoiseChoice,
    source: str,
    frame: str,
) -> IdentificationResult:
    """Identify from points, report honestly (module docstring)."""
    check_model(model)
    if method not in POINT_METHODS:
        raise CalibError(
            f"method: {method!r} needs full poses (the inverse-kinematic residual); point "
            f"measurements take {' or '.join(POINT_METHODS)}"
        )
    weights, notes = noise.noise, [noise.origin]
    if noise.estimate:
        weights, text = _estimate(nominal, targets, m, model, frame, source)
        notes = [text]
    result = _converged(identify_points(nominal, targets, m, model, weights, frame, source=source))
    warnings = list(records(WarningCode.STROKE, stroke_warnings(nominal, m.encoders)))
    outliers: tuple[int, ...] = ()
    if method == "gls-robust":
        result, outliers, extra = _robust(
            nominal, targets, m, model, weights, frame, source, result
        )
        warnings += extra
    fit = result.adequacy
    if fit is not None and not fit.passed and not noise.estimate:
        text = adequacy_warning(fit, model, method, frame)
        warnings.append(WarningRecord(WarningCode.INADEQUATE, text))
        if method != "gls-robust":
            line = point_standing_out(result, m, model, weights)
            warnings += records(WarningCode.POSE_STANDS_OUT, [line])
    if fit is not None and noise.assumed:
        result = scale_by_variance_factor(result, fit.variance_factor)
        notes.append(variance_factor_note(fit.variance_factor))
    radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
    check_determined(result.covariance, parameter_names(model), radius, source)
    far = far_joint_warnings(nominal, result.design, result.parameter_std)
    warnings += records(WarningCode.FAR_JOINTS, far)
    stated = not (noise.assumed or noise.estimate or noise.noise is ASSUMED_POINT_NOISE)
    warnings += records(WarningCode.RESIDUALS_TOO_SMALL, too_small_warnings(fit, stated))
    return dataclasses.replace(
        result,
        method=method,
        outliers=outliers,
        notes=(*notes, *result.notes),
        warnings=tuple(warnings),
        noise_origin=choice_kind(noise),
        point_noise=weights,
    )


def _converged(result: IdentificationResult) -> IdentificationResult:
    if result.status != Status.CONVERGED:
        last = result.trace[-1]
        raise ConvergenceError(
            f"point identification did not converge in {result.iterations} iterations "
            f"(last step {last.step_norm:.3g}); no result written"
        )
    return result


def _robust(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise,
    frame: str,
    source: str,
    plain: IdentificationResult,
) -> tuple[IdentificationResult, tuple[int, ...], list[WarningRecord]]:
    """Reject poses standing out from the others; decline when the residuals are large
    everywhere or too many stand out (a model or noise error, not outliers)."""
    n, dof = len(m), 3 * m.n_targets
    # Huber-reweighted fits first (as calib.estimation.robust): one blunder then no longer spreads
    # into every pose's residual before the poses are judged against each other.
    k = float(np.sqrt(chdtri(dof, 0.01)))
    fitted = plain
    for _ in range(_HUBER_ROUNDS):
        d = np.sqrt(_mahalanobis2(fitted, m, model, noise))
        weights = k / np.maximum(d, k)
        fitted = identify_points(
            nominal, targets, m, model, noise, frame, source=source, weights=weights
        )  # fmt: skip
    d2 = _mahalanobis2(fitted, m, model, noise)
    scale = max(1.0, float(np.median(d2)) / float(chdtri(dof, 0.5)))
    if scale > _LARGE_EVERYWHERE:
        return (
            plain,
            (),
            [
                WarningRecord(
                    WarningCode.MODEL_ERROR,
                    "model error suspected, no pose rejected: the residuals are "
                    f"{math.sqrt(scale):.3g}x the noise model on the median pose (try "
                    "--noise estimate, --model 48)",
                )
            ],
        )
    flagged = np.flatnonzero(d2 > scale * float(chdtri(dof, _FALSE_ALARM / n)))
    if flagged.size > _MAX_OUTLIER_FRACTION * n:
        return (
            plain,
            (),
            [
                WarningRecord(
                    WarningCode.MODEL_ERROR,
                    f"model error suspected, no pose rejected: {flagged.size} of {n} poses "
                    "stand out",
                )
            ],
        )
    if not flagged.size:
        return plain, (), []
    kept = m.subset(np.setdiff1d(np.arange(n), flagged))
    refit = identify_points(nominal, targets, kept, model, noise, frame, source=source)
    rows = ", ".join(str(csv_line(int(i))) for i in flagged)
    return (
        dataclasses.replace(
            refit,
            notes=(
                *refit.notes,
                f"rejected poses (their file lines): {rows}",
            ),
        ),
        tuple(int(i) for i in flagged),
        [],
    )


def point_standing_out(
    result: IdentificationResult, m: PointMeasurements, model: Model, noise: PointNoise
) -> str | None:
    """The line of the worst pose when some stand out at a plain fit by _robust's rule
    (robust median scale, chi-square(3m) quantile at 1 % / n, at most a quarter of the
    poses), else None: a blunder in one row fails the adequacy test of all of them."""
    n, dof = len(m), 3 * m.n_targets
    d2 = _mahalanobis2(result, m, model, noise)
    scale = max(1.0, float(np.median(d2)) / float(chdtri(dof, 0.5)))
    flagged = np.flatnonzero(d2 > scale * float(chdtri(dof, _FALSE_ALARM / n)))
    if flagged.size == 0 or flagged.size > _MAX_OUTLIER_FRACTION * n:
        return None
    worst = int(flagged[np.argmax(d2[flagged])])
    return (
        f"the largest pose residual is at line {csv_line(worst)}, "
        f"{math.sqrt(d2[worst] / (scale * dof)):.3g}x the median pose's ({flagged.size} "
        "pose(s) stand out at this fit): a blunder there? --method gls-robust rejects "
        "such poses and fits again"
    )


def _mahalanobis2(
    result: IdentificationResult, m: PointMeasurements, model: Model, noise: PointNoise
) -> Array:
    tb = None if result.frames is None else result.frames.base_in_tracker
    if result.targets is None:
        raise InputError("result: no targets, not a result identified from points")
    lin = point_linearise(result.design, result.targets, tb, m, model, noise)
    out: Array = np.sum(lin.whitened**2, axis=1)
    return out


def _estimate(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model,
    frame: str,
    source: str,
) -> tuple[PointNoise, str]:
    """REML of the point and encoder sigmas (distance term held at 0), GLS in between
    (calib.statistics.noise_estimate.alternate, as for poses)."""

    def fitted(noise: PointNoise) -> tuple[Array, Array, Array]:
        result = identify_points(nominal, targets, m, model, noise, frame, source=source)
        tb = None if result.frames is None else result.frames.base_in_tracker
        if result.targets is None:
            raise CalibError(f"{source}: the point identification returned no targets")
        lin = point_linearise(result.design, result.targets, tb, m, model, noise)
        J = lin.jacobian @ gauge_basis(nominal, model, m.n_targets, tb is not None)
        d = lin.residuals.shape[1]
        Q = np.empty((2, len(m), d, d))
        Q[0] = np.eye(d)[None]
        Q[1] = lin.encoder_lever @ np.swapaxes(lin.encoder_lever, -1, -2)
        return lin.residuals, J, Q

    def weighting(sigma: Array) -> PointNoise:
        return PointNoise(float(sigma[0]), 0.0, float(sigma[1]))

    start = np.array([_VCE_START.sigma_point, _VCE_START.sigma_encoder])
    noise, comps, _ = alternate(fitted, weighting, _VCE_START, start)
    parts = []
    for k, name in enumerate(("point", "encoder")):
        err = f" +- {comps.std_error[k] * 1e6:.2g}" if comps.estimable[k] else " (not estimable)"
        parts.append(f"{name} {comps.sigma[k] * 1e6:.3g}{err} um")
    return noise, "noise estimated from the residuals (REML variance components): " + ", ".join(
        parts
    )
