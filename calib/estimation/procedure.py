"""What `python -m calib identify` does with its inputs, shared with the bench's experiments.

Guards on the data (quaternion order, plausibility against the nominal design, readings
outside the stroke), the noise to weight by (options, else the measurement metadata, else
an assumption that is stated, or estimated from the residuals), the chosen method, then
honest uncertainty: the model-adequacy test in every result, a warning when it fails,
parameter std scaled by the a-posteriori variance factor when the noise was assumed, and
a warning for joints that moved implausibly far. The bench calls the same function, so a
recorded run reproduces exactly through the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from calib.errors import CalibError, ConvergenceError
from calib.estimation.core import unconverged
from calib.estimation.gauge import allowed_directions
from calib.estimation.gls_large import LARGE, check_normal_rank, normal_equations
from calib.estimation.honest import TREND_SAMPLE, honest_step
from calib.estimation.methods import ASSUMED_NOISE, METHODS
from calib.estimation.noise_source import NoiseChoice, NoiseComponents, choice_kind
from calib.estimation.noise_source import resolve_noise as resolve
from calib.estimation.paper import check_distinct_poses
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import N_FRAME, Estimate, linearise
from calib.estimation.registration import FRAME_PARAMETER_NAMES, closed_form_frames
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import standing_out_warning
from calib.estimation.terms_gls import PoseLegLengths
from calib.mechanism.design import Design, Model, chain_size, check_model, parameter_names
from calib.mechanism.frames import Frames, check_frame, platform_in_base
from calib.mechanism.terms import TermSettings
from calib.observations.noise import METADATA_KEY, PoseNoise, check_plausible, noise_from_metadata
from calib.observations.plausibility import (
    check_consistent,
    check_quaternion_order,
    duplicate_warnings,
    exact_fit_warning,
    stroke_warnings,
)
from calib.observations.poses import Measurements
from calib.statistics.adequacy import Adequacy, adequacy_test
from calib.statistics.fisher import whitened_system
from calib.statistics.noise_estimate import estimate_noise
from calib.statistics.rank import check_determined, gauge_fixed_covariance
from calib.statistics.term_tests import TermTest, missing_terms, term_tests
from calib.warning_records import WarningCode, records

# What a pose campaign weights by (calib.estimation.noise_source.NoiseChoice).
PoseNoiseChoice = NoiseChoice[PoseNoise]


def _plausible(noise: PoseNoise, m: Measurements, names: Mapping[str, str]) -> None:
    check_plausible(noise, m.positions, m.encoders, names)


# The noise model of a pose tracker, for the one resolution (resolve_noise).
POSE_NOISE = NoiseComponents[PoseNoise, Measurements](
    fields={"--noise-pos": "sigma_position", "--noise-rot": "sigma_rotation",
            "--noise-enc": "sigma_encoder"},
    refused={},
    key=METADATA_KEY,
    read=noise_from_metadata,
    assumed=ASSUMED_NOISE,
    estimate_start=ASSUMED_NOISE,
    # A tracker sigma alone is still the assumed tracker's level; the assumed encoder
    # sigma, 0, claims no level: giving both tracker sigmas is enough.
    level=frozenset({"sigma_position", "sigma_rotation"}),
    remedy="give a positive encoder sigma, or positive position and orientation sigmas (or "
    "use the paper's unweighted method)",
    plausible=_plausible,
)  # fmt: skip


def resolve_noise(
    measurements: Measurements,
    source: str,
    sigma_position: float | None = None,
    sigma_rotation: float | None = None,
    sigma_encoder: float | None = None,
    estimate: bool = False,
) -> PoseNoiseChoice:
    """The noise of a pose campaign (calib.estimation.noise_source.resolve_noise)."""
    options = (sigma_position, sigma_rotation, sigma_encoder)
    return resolve(POSE_NOISE, measurements, measurements.metadata, source, options, estimate)


def _check_choices(model: Model, frame: str, method: str) -> None:
    """The model, frame and method named: known ones (CalibError naming the choices)."""
    check_model(model)
    check_frame(frame)
    if method not in METHODS:
        raise CalibError(f"method: unknown {method!r}; choose from {', '.join(sorted(METHODS))}")


def identify_measurements(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    method: str,
    noise: PoseNoiseChoice,
    source: str = "measurements",
    frame: str = "base",
    settings: TermSettings | None = None,
) -> IdentificationResult:
    """Guard the data, identify with METHODS[method], and report honestly (module doc).

    `frame`: "base" (the poses are the platform frame in the base frame) or "tracker" (a
    target frame in the tracker's own frame: both frames are identified too).
    `settings`: the nominal's reference temperature and load, for the test of unmodelled
    terms (calib.statistics.term_tests).
    """
    _check_choices(model, frame, method)
    check_distinct_poses(measurements, chain_size(model), source)
    # The guards judge the data as a whole: an even sample says the same, for less.
    sample = measurements.evenly_spaced(GUARD_SAMPLE)
    check_quaternion_order(nominal, sample, source)
    frames = None if frame == "base" else closed_form_frames(nominal, sample, source)
    check_consistent(nominal, measurements, source, frames)
    weights, notes = noise.noise, [noise.origin]
    if noise.estimate:
        found = estimate_noise(nominal, measurements, model, frame)
        weights, notes = found.noise, [found.describe()]
    check_poses_determine(nominal, measurements, model, weights, source, frames)
    result = _identified(nominal, measurements, model, method, weights, frame, frames, source)
    if noise.estimate and result.outliers:
        # The outliers inflated the estimate: estimate again on the poses kept.
        kept = measurements.subset(np.setdiff1d(np.arange(len(measurements)), result.outliers))
        found = estimate_noise(nominal, kept, model, frame)
        weights, notes = found.noise, [found.describe() + " (on the poses kept)"]
        result = _identified(nominal, measurements, model, method, weights, frame, frames, source)
    if result.adequacy is None:  # the paper's method: the test at its own solution
        result = dataclasses.replace(
            result, adequacy=_adequacy_at(result, measurements, model, weights)
        )
    warnings = list(records(WarningCode.STROKE, stroke_warnings(nominal, measurements.encoders)))
    warnings += records(WarningCode.DUPLICATE_ROWS, duplicate_warnings(measurements))
    warnings += result.warnings
    missing = _missing_terms(nominal, result, measurements, weights, model, settings)
    warnings += records(WarningCode.MISSING_TERM, [t.describe() for t in missing])
    obs = PoseObservations(nominal, measurements, model, weights, tracker=frame == "tracker")
    result, more, warnings = honest_step(
        obs, Estimate(result.design, result.frames),
        dataclasses.replace(result, warnings=tuple(warnings)), method, frame, noise,
        ASSUMED_NOISE, tuple(t.term for t in missing),
        exact_fit_warning(len(measurements), model),
    )  # fmt: skip
    notes += more
    return dataclasses.replace(
        result,
        notes=tuple(notes) + result.notes if method != "paper" else result.notes,
        warnings=tuple(warnings),
        noise_origin=choice_kind(noise),
    )


# Poses the guards and the closed-form start look at (an even sample of larger sets).
GUARD_SAMPLE = 2000
# The poses the unmodelled-term tests use: 30000 residuals find a term far below the
# noise, and the stacked Jacobian they project on stays a few tens of MB.
TERM_SAMPLE = 5000


def _identified(
    nominal: Design,
    m: Measurements,
    model: Model,
    method: str,
    noise: PoseNoise,
    frame: str,
    frames: Frames | None,
    source: str,
) -> IdentificationResult:
    """METHODS[method]'s result, or ConvergenceError naming the file and, when one pose
    stands out at the nominal design (a blunder usually is why), its line."""
    try:
        result = METHODS[method](nominal, m, model, noise, frame)
        why = unconverged(result)
        if why is None:
            return result
    except ConvergenceError as exc:
        why = str(exc)
    hint = (
        standing_out_warning(
            PoseObservations(nominal, m, model, noise, tracker=frames is not None),
            Estimate(nominal, frames),
            fitted=False,
        )
        if len(m) <= TREND_SAMPLE
        else None
    )
    raise ConvergenceError(
        f"{source}: {why}; no result written" + (f"; {hint}" if hint else "")
    ) from None


def _inliers(m: Measurements, result: IdentificationResult) -> Measurements:
    if not result.outliers:
        return m
    return m.subset(np.setdiff1d(np.arange(len(m)), result.outliers))


def _adequacy_at(
    result: IdentificationResult, m: Measurements, model: Model, noise: PoseNoise
) -> Adequacy | None:
    """The adequacy test of the weighted residuals at a (non-GLS) solution."""
    lin = linearise(result.design, m, model, noise, result.frames)
    if lin.whitened.size <= model:
        return None
    return adequacy_test(lin.whitened, model)


def _missing_terms(
    nominal: Design,
    result: IdentificationResult,
    m: Measurements,
    noise: PoseNoise,
    model: Model,
    settings: TermSettings | None,
) -> list[TermTest]:
    """The unmodelled terms the residuals point to (calib.statistics.term_tests), tested
    on the inliers (an even sample of TERM_SAMPLE rows, in their order)."""
    kept = _inliers(m, result).evenly_spaced(TERM_SAMPLE)
    obs = PoseLegLengths(nominal, kept, model, noise, tracker=result.frames is not None)
    estimate = Estimate(result.design, result.frames)
    return missing_terms(term_tests(obs, estimate, kept.encoders, settings or TermSettings()))


def check_poses_determine(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    source: str,
    frames: Frames | None = None,
) -> None:
    """Raise IdentifiabilityError unless the poses determine every parameter direction.

    Exactly lost directions are named by the rank check; directions whose Cramer-Rao std at
    the nominal design exceeds DETERMINED_FRACTION of the platform radius (e.g.
    translation-only poses with tracker jitter) by check_determined. With `frames` (the
    closed-form registration) the gauge-fixed parameters are checked.
    """
    check_distinct_poses(measurements, chain_size(model), source)
    names = parameter_names(model)
    radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
    if len(measurements) >= LARGE:
        # Many poses: the information accumulated in chunks, not the stacked Jacobian.
        U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
        N = normal_equations(nominal, frames, measurements, model, noise, U)[0]
        check_normal_rank(N, names + (FRAME_PARAMETER_NAMES if frames else ()), source, U)
        inv = np.asarray(np.linalg.inv(N), dtype=np.float64)
        cov = inv if U is None else U @ inv @ U.T
        check_determined(cov[:model, :model], names, radius, source)
        return
    p, R = measurements.positions, measurements.rotations
    if frames is not None:
        p, R = platform_in_base(frames, p, R)
    W = whitened_system(nominal, p, R, noise, model, frames)
    U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
    every = names + (FRAME_PARAMETER_NAMES if frames else ())
    cov = gauge_fixed_covariance(W, every, source, U)[0]
    check_determined(cov[:model, :model], names, radius, source)
