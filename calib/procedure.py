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
from dataclasses import dataclass

import numpy as np

from calib.adequacy import Adequacy, adequacy_test, too_small_warnings
from calib.errors import CalibError, ConvergenceError, IdentifiabilityError, InputError
from calib.fisher import whitened_system
from calib.frames import Frames, check_frame, platform_in_base
from calib.gauge import allowed_directions
from calib.geometry import Design, Model, chain_size, check_model, parameter_names
from calib.gls import Estimate
from calib.gls_large import LARGE, check_normal_rank, normal_equations
from calib.guards import (
    check_quaternion_order,
    duplicate_warnings,
    exact_fit_warning,
    far_joint_warnings,
    stroke_warnings,
)
from calib.identifiability import check_determined, check_rank
from calib.identify import check_distinct_poses
from calib.kinematics import leg_lengths
from calib.measurements import Measurements
from calib.methods import ASSUMED_NOISE, METHODS
from calib.noise import OPTION_NAMES, PoseNoise, check_plausible, noise_from_metadata
from calib.noise_estimate import estimate_noise
from calib.noise_source import choice_kind
from calib.problem import N_FRAME, linearise
from calib.registration import FRAME_PARAMETER_NAMES, closed_form_frames
from calib.result import IdentificationResult, Status
from calib.robust import RobustOptions, model_error_trends, standing_out_warning
from calib.textfile import csv_line
from calib.whiten import inverse_from_whitened

# A measured leg length (L0 + s q) further than this fraction from the length the nominal
# design gives at the measured pose is not a geometric error but a wrong file, unit
# (mm vs m) or leg order: real joint errors are a few per mille of a leg at most.
PLAUSIBLE_LENGTH_MISMATCH = 0.25


def check_consistent(
    design: Design, m: Measurements, source: str, frames: Frames | None = None
) -> None:
    """Raise InputError when measured leg lengths are implausible for the nominal design.

    With `frames` the measured poses are first taken into the base frame.
    """
    measured = design.leg_offsets[None, :] + design.leg_scales[None, :] * m.encoders
    p, R = m.positions, m.rotations
    if frames is not None:
        p, R = platform_in_base(frames, p, R)
    nominal = leg_lengths(design, p, R)
    mismatch = np.abs(measured - nominal) / nominal
    off = mismatch > PLAUSIBLE_LENGTH_MISMATCH
    whole = np.flatnonzero(np.all(off, axis=1))
    if whole.size and whole.size < 0.5 * len(m) and whole[0] <= np.argwhere(off)[0, 0]:
        # Every leg of a row is off while most rows fit: that row's pose columns, not one
        # encoder, are wrong (every row off is a unit or design mismatch, named below).
        row = int(whole[0])
        raise InputError(
            f"{source}: line {csv_line(row)}, columns x..qz: the measured pose is far from "
            "where the legs put the platform (every leg off by more than "
            f"{PLAUSIBLE_LENGTH_MISMATCH:.0%}; a wrong or mistyped pose"
            + (", or poses in the tracker's frame (--frame tracker)?)" if frames is None else ")")
        )
    bad = np.argwhere(off)
    if bad.size:
        row, leg = int(bad[0, 0]), int(bad[0, 1])  # the first offender in file order
        where = "at the measured pose" if frames is None else "at the registered pose"
        hint = "wrong units, file or leg order?"
        if frames is None:
            hint = (
                "wrong units, file or leg order, or poses in the tracker's frame (--frame tracker)?"
            )
        raise InputError(
            f"{source}: line {csv_line(row)}, column q{leg + 1}: leg length L0+s*q ="
            f" {measured[row, leg]:.6g} m but the nominal design gives"
            f" {nominal[row, leg]:.6g} m {where} (off by more than"
            f" {PLAUSIBLE_LENGTH_MISMATCH:.0%}; {hint})"
        )


@dataclass(frozen=True)
class NoiseChoice:
    """The noise an identification weights by, and a sentence saying where it came from.

    Attributes:
        noise: the sigmas (the starting values when `estimate`).
        origin: one sentence for the summary.
        assumed: neither options nor metadata gave it (std then scaled by the variance factor).
        estimate: estimate the sigmas from the residuals (`--noise estimate`).
    """

    noise: PoseNoise
    origin: str
    assumed: bool = False
    estimate: bool = False


def resolve_noise(
    measurements: Measurements,
    source: str,
    sigma_position: float | None = None,
    sigma_rotation: float | None = None,
    sigma_encoder: float | None = None,
    estimate: bool = False,
) -> NoiseChoice:
    """Each sigma from its option if given, else from the metadata, else ASSUMED_NOISE.

    Recorded noise that cannot weight (a noise-free bench run) is replaced by ASSUMED_NOISE
    (on exact data every weighting gives the same solution); options that cannot weight,
    or sigmas larger than the motion (calib.noise.check_plausible), raise CalibError. With
    `estimate` the sigmas are estimated from the residuals and no option may give them.
    """
    given = {
        "sigma_position": sigma_position,
        "sigma_rotation": sigma_rotation,
        "sigma_encoder": sigma_encoder,
    }
    overrides = {k: v for k, v in given.items() if v is not None}
    if estimate:
        if overrides:
            raise CalibError(
                "noise options: --noise estimate estimates every sigma; do not also give "
                + ", ".join(OPTION_NAMES[k] for k in sorted(overrides))
            )
        return NoiseChoice(ASSUMED_NOISE, "noise estimated from the residuals", estimate=True)
    recorded = noise_from_metadata(measurements.metadata, source)
    base, origin = (ASSUMED_NOISE, "assumed") if recorded is None else (recorded, "metadata")
    noise = dataclasses.replace(base, **overrides)
    if overrides:
        origin = "options" if len(overrides) == 3 else f"options and {origin}"
    if not noise.can_weight and overrides:
        raise CalibError(
            f"noise options: {noise.describe()} cannot weight residuals; give a positive "
            "encoder sigma, or positive position and orientation sigmas (or use the paper's "
            "unweighted method)"
        )
    if not noise.can_weight:
        return NoiseChoice(
            ASSUMED_NOISE,
            f"{noise.describe()} ({origin}) cannot weight residuals; assumed "
            f"{ASSUMED_NOISE.describe()} instead (any positive weighting solves noise-free "
            "data exactly)",
        )
    names = {k: OPTION_NAMES[k] if k in overrides else f"{source}: noise.{k}" for k in given}
    check_plausible(noise, measurements.positions, measurements.encoders, names)
    if origin == "assumed":
        return NoiseChoice(noise, f"noise not given, assumed {noise.describe()}", assumed=True)
    if recorded is None and not {"sigma_position", "sigma_rotation"} <= set(overrides):
        # A tracker sigma is the assumed tracker's: the level is still a guess, so the
        # std are rescaled by the variance factor as when nothing was given. (The assumed
        # encoder sigma, 0, claims no level: giving both tracker sigmas is enough.)
        return NoiseChoice(
            noise, f"noise partly given ({origin}): {noise.describe()}", assumed=True
        )
    return NoiseChoice(noise, f"noise from {origin}: {noise.describe()}")


def identify_measurements(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    method: str,
    noise: NoiseChoice,
    source: str = "measurements",
    frame: str = "base",
) -> IdentificationResult:
    """Guard the data, identify with METHODS[method], and report honestly (module doc).

    `frame`: "base" (the poses are the platform frame in the base frame) or "tracker" (a
    target frame in the tracker's own frame: both frames are identified too).
    """
    check_model(model)
    check_frame(frame)
    if method not in METHODS:
        raise CalibError(f"method: unknown {method!r}; choose from {', '.join(sorted(METHODS))}")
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
    warnings = list(stroke_warnings(nominal, measurements.encoders))
    warnings += duplicate_warnings(measurements)
    warnings += list(result.warnings)
    fit = result.adequacy
    if fit is not None and not fit.passed and not noise.estimate:
        warnings.append(adequacy_warning(fit, model, method, frame, noise))
        if method != "gls-robust" and len(measurements) <= TREND_SAMPLE:
            estimate = Estimate(result.design, result.frames)
            warnings.append(standing_out_warning(estimate, measurements, weights, model) or "")
    if fit is None:
        warnings.append(exact_fit_warning(len(measurements), model))
    if fit is not None and noise.estimate:
        notes.append(
            "the adequacy test is no test here: the noise was estimated from these "
            "residuals (chi-square / dof = 1 by construction); the per-leg trend test checks "
            "the model instead"
        )
    if fit is not None and noise.assumed and method != "paper":
        result = scale_by_variance_factor(result, fit.variance_factor)
        notes.append(
            f"parameter_std scaled by the a-posteriori variance factor "
            f"{fit.variance_factor:.4g} (std x {np.sqrt(fit.variance_factor):.3g}): the "
            "noise was assumed, not given"
        )
        radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
        try:
            check_determined(result.covariance, parameter_names(model), radius, source)
        except IdentifiabilityError as exc:
            # At the residuals' own scale the parameters are not determined: whether from
            # noise or from a blunder, the user must not read the numbers as a calibration.
            warnings.append(
                "with the std rescaled to the residuals, the result is not determined: "
                + str(exc).split(": ", 1)[-1].split(": use poses")[0]
                + " (an outlier or a model error? see the other warnings, try --method "
                "gls-robust, or give the real noise)"
            )
    if not any("model error suspected" in w for w in warnings):
        trends = model_error_trends(
            Estimate(result.design, result.frames),
            _inliers(measurements, result).evenly_spaced(TREND_SAMPLE), weights, model,
            RobustOptions().trend_alpha,
        )  # fmt: skip
        if trends:
            warnings.append("model error suspected: " + "; ".join(trends))
    warnings += far_joint_warnings(nominal, result.design, result.parameter_std)
    warnings += too_small_warnings(
        fit, not (noise.assumed or noise.estimate or noise.noise is ASSUMED_NOISE)
    )
    return dataclasses.replace(
        result,
        notes=tuple(notes) + result.notes if method != "paper" else result.notes,
        warnings=tuple(w for w in warnings if w),
        noise_origin=choice_kind(noise),
    )


# Poses the guards and the closed-form start see (an even sample); the trend test's (ample).
GUARD_SAMPLE, TREND_SAMPLE = 2000, 20000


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
        if result.status == Status.CONVERGED:
            return result
        why = (
            f"{result.method} identification did not converge in {result.iterations} "
            f"iterations (last step {result.trace[-1].step_norm:.3g}, condition number "
            f"{result.condition_number:.3g})"
        )
    except ConvergenceError as exc:
        why = str(exc).removeprefix(f"{source}: ").removesuffix("; no result written")
    hint = (
        standing_out_warning(Estimate(nominal, frames), m, noise, model, fitted=False)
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


def scale_by_variance_factor(result: IdentificationResult, factor: float) -> IdentificationResult:
    """Every covariance and std of the result times the variance factor (std by its root)."""
    root = float(np.sqrt(factor))
    return dataclasses.replace(
        result,
        parameter_std=result.parameter_std * root,
        covariance=result.covariance * factor,
        frame_covariance=None
        if result.frame_covariance is None
        else result.frame_covariance * factor,
        target_std=None if result.target_std is None else result.target_std * root,
    )


def adequacy_warning(
    fit: Adequacy, model: Model, method: str, frame: str, noise: NoiseChoice
) -> str:
    """The one-line warning of a failed adequacy test, suggesting only what was not tried."""
    tries = []
    if method != "gls-robust":
        tries.append("--method gls-robust (outlier poses)")
    if model != 48:
        tries.append("--model 48 (leg offsets and scales)")
    if frame != "tracker":
        tries.append("--frame tracker (the tracker measures in its own frame)")
    if not noise.estimate:
        tries.append(
            "the real noise figures (--noise estimate only after the model fits: it "
            "absorbs model error into the noise)"
        )
    advice = "try " + ", ".join(tries) if tries else "an error outside the model remains"
    # chdtrc underflows to 0 below the smallest double: say so rather than "p = 0".
    p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
    return (
        f"the residuals are {fit.residual_factor:.3g}x larger than the noise model "
        f"(chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}); {advice}"
    )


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
    if frames is None:
        check_rank(W, names, source)
        check_determined(inverse_from_whitened(W), names, radius, source)
        return
    U = allowed_directions(nominal, model, N_FRAME)
    check_rank(W @ U, names + FRAME_PARAMETER_NAMES, source, U)
    cov = (U @ inverse_from_whitened(W @ U) @ U.T)[:model, :model]
    check_determined(cov, names, radius, source)
