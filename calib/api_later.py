"""Later campaigns through the API: validate a result on held-out poses, re-register it.

`validate` is `calib validate`, `register` is `calib register` (calib.cli.later prints and
writes what these return). A later campaign (the tracker moved, or held-out poses) is
measured against a calibrated geometry: `register` finds its frames with the geometry
fixed, `validate` gives the held-out residuals before (nominal) and after (result), the
frames re-registered to each geometry in the tracker frame. Pose and point data alike.

Both say when the data do not fit: the chi-square of the whitened residuals against the
noise model (calib.statistics.adequacy; stored as "adequacy"), the line of a pose that stands out,
and for `validate` an "after" worse than the "before". Warnings are typed records
(calib.warning_records), their messages the JSON's "warnings".
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.api_types import (
    Data,
    Design,
    Frame,
    Noise,
    Report,
    Result,
    as_data,
    as_design,
    as_frame,
)
from calib.errors import CalibError, InputError
from calib.estimation.chain_validation import chain_holdouts, chain_registration
from calib.estimation.geometry_share import EXACT, GeometryShare
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.noise_source import N, NoiseChoice, campaign_noise
from calib.estimation.point_problem import N_TRACKER
from calib.estimation.point_procedure import ASSUMED_POINT_NOISE, resolve_point_noise
from calib.estimation.point_register import (
    PointRegistration,
    evaluate_points,
    format_point_holdout,
    point_label,
    register_points,
    with_share,
)
from calib.estimation.pose_model import register_frames
from calib.estimation.problem import N_FRAME, base_poses
from calib.estimation.procedure import resolve_noise
from calib.estimation.registration import Registration
from calib.estimation.result import Status
from calib.estimation.terms_apply import with_terms_applied
from calib.estimation.validation import (
    Holdout,
    evaluate,
    geometry_variances,
    holdout_adequacy,
    pose_share,
    standing_out_line,
    validate_warnings,
)
from calib.estimation.validation_table import format_holdout
from calib.mechanism import design as geometry
from calib.mechanism.ik import residuals
from calib.observations.noise import ORIGIN_KEY, PoseNoise
from calib.observations.plausibility import (
    check_consistent,
    check_not_a_plan,
    check_quaternion_order,
    duplicate_warnings,
    repeated_rows_warnings,
)
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements, metadata_path
from calib.statistics.adequacy import Adequacy, too_small_warnings
from calib.threads import pinned
from calib.warning_records import WarningCode, WarningRecord, messages, records

# The calibration campaign's own fit figures, which do not describe a later campaign.
CAMPAIGN_FIELDS = frozenset(
    {"residual_rms", "adequacy", "notes", "warnings", "trace", "outlier_rows", "outlier_lines",
     "iterations", "status", "noise", "registration", "base_in_tracker", "marker_in_platform",
     "noise_origin", "point_noise"}
)  # fmt: skip
TARGETS_NEEDED = "point measurements need the target positions"
# What rows repeated exactly do to each command's figures
# (calib.observations.plausibility.duplicate_warnings).
REPEATS_VALIDATE = "narrow the held-out test"
REPEATS_REGISTER = "narrow the registration's test"


def _point_rows(points: PointMeasurements) -> NDArray[np.float64]:
    """The data rows (n, 3m + 6) of a point campaign."""
    return np.concatenate([points.points.reshape(len(points), -1), points.encoders], axis=1)


def _repeats(rows_warnings: tuple[str, ...]) -> list[WarningRecord]:
    return list(records(WarningCode.DUPLICATE_ROWS, rows_warnings))


def _weighting(
    resolved: NoiseChoice[N], given: Noise, metadata: Any, result: Result
) -> tuple[NoiseChoice[N], str]:
    """The noise a later campaign is weighed by and its "noise_origin": the options', the
    campaign sidecar's, else the result's own stated noise (calib.estimation.noise_source),
    else the assumed tracker."""
    return campaign_noise(resolved, given.sigmas, metadata, result.content, result.design.source)


def _notes(choice: Any, kind: str) -> tuple[str, ...]:
    """The note a user needs when the campaign is weighed by the result's noise."""
    return (choice.origin,) if kind.startswith("result") else ()


def _given(noise: Noise | None, what: str) -> Noise:
    if noise is None:
        return Noise()
    if noise.estimate:
        raise InputError(f"noise: {what} weights by known noise; it cannot estimate it")
    return noise


def _register_warnings(
    fit: Adequacy | None, line: str | None, what: str, stated: bool
) -> list[WarningRecord]:
    """`fit` None: the noise is only assumed, nothing is tested (as validate)."""
    out = []
    if fit is not None and not fit.passed:
        p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
        text = (
            f"the {what} residuals are {fit.residual_factor:.3g}x the noise model after "
            f"registration (chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}): the "
            "geometry does not describe this campaign's machine (a nominal or another "
            "machine's result, the machine changed, a blunder) or the noise figures are too "
            "small; the frames are written but rest on a geometry that does not fit"
        )
        out.append(WarningRecord(WarningCode.INADEQUATE, text))
    out += records(WarningCode.POSE_STANDS_OUT, [line])
    return out + list(records(WarningCode.RESIDUALS_TOO_SMALL, too_small_warnings(fit, stated)))


def _describe(fit: Adequacy | None, origin: str) -> str:
    return f"model adequacy not tested: {origin}" if fit is None else fit.describe()


def _carried(result: Result) -> dict[str, Any]:
    # The geometry and its uncertainty carry over; the calibration campaign's own fit
    # figures do not describe this campaign and are left out.
    return {k: v for k, v in result.content.items() if k not in CAMPAIGN_FIELDS}


@pinned
def register(
    result: Result, data: Data | Measurements | PointMeasurements, noise: Noise | None = None
) -> Result:
    """`calib register`: the frames of a later campaign with the result's geometry fixed.

    Args:
        result: the calibration (calib.estimation.paper, or calib.read_result of its file).
        data: the later campaign (calib.read_measurements), pose or point data.
        noise: the noise to weight by (None: the sidecar's, else an assumed tracker).
    Returns the result JSON with the new frames and a "registration" entry.
    """
    given, data = _given(noise, "registration"), as_data(data)
    if isinstance(data.values, PointMeasurements):
        return _register_points(result, data.values, data.source, given)
    m, source, design = data.values, data.source, result.design.geometry
    check_not_a_plan(m.metadata, source)
    if isinstance(design, geometry.Design):
        m = with_terms_applied(
            design, result.design.terms, result.design.settings, m, "tracker", source
        )
    choice, kind = _weighting(
        resolve_noise(m, str(metadata_path(source)), *given.sigmas), given, m.metadata, result
    )
    if isinstance(design, geometry.Design):
        reg, leg_r, share = _pose_registration(design, result, m, choice.noise, source)
    else:  # PUS, RSS
        reg, leg_r, share = chain_registration(design, result.content, m, choice.noise, source)
    if reg.status != Status.CONVERGED:
        raise CalibError(f"{source}: registration did not converge in {reg.iterations} steps")
    content = _carried(result)
    content.update(reg.frames.to_dict())
    content["frame"] = "tracker"
    # With assumed noise nothing is tested (the rule of validate and identify).
    stated = not (choice.assumed or choice.estimate or choice.noise is ASSUMED_NOISE)
    fit = holdout_adequacy(reg.whitened, N_FRAME, share) if stated else None
    line = standing_out_line(reg.whitened, leg_r, N_FRAME, lambda c: f"leg {c + 1}",
                             "residual", share)  # fmt: skip
    warnings = _repeats(duplicate_warnings(m, REPEATS_REGISTER))
    warnings += _register_warnings(fit, line, "leg", stated)
    entry: dict[str, Any] = {
        "measurements": source,
        "iterations": reg.iterations,
        "residual_rms": reg.residual_rms,
        "noise": choice.origin,
        ORIGIN_KEY: kind,
    }
    summary = (
        f"registered the frames of {len(m)} poses with the geometry of "
        f"{result.design.source} fixed: {reg.iterations} iterations, leg residual RMS "
        f"{reg.residual_rms * 1e6:.4g} um\n{_describe(fit, choice.origin)}"
    )
    notes = _notes(choice, kind)
    return _registered(result, content, entry, fit, share.allowance, warnings, summary, notes)


def _pose_registration(
    design: geometry.Design, result: Result, m: Measurements, noise: PoseNoise, source: str
) -> tuple[Registration, NDArray[np.float64], GeometryShare]:
    """A UPS geometry's registration, its leg residuals (n, 6) [m] and geometry share."""
    check_quaternion_order(design, m, source)
    reg = register_frames(design, m, noise, source=source)
    # Poses in another unit or frame make the registration fail: name the cause first.
    check_consistent(design, m, source, reg.frames)
    variances = geometry_variances(result.content, result.design.source)
    share = pose_share(design, m, reg.frames, noise, variances)
    p, R = base_poses(m, reg.frames)
    return reg, residuals(design, p, R, m.encoders), share


def _registered(
    result: Result,
    content: dict[str, Any],
    entry: dict[str, Any],
    fit: Adequacy | None,
    allowance: float,
    warnings: list[WarningRecord],
    summary: str,
    notes: tuple[str, ...],
) -> Result:
    """`content` with its "registration" entry (the fit, allowance and warnings added)."""
    if fit is not None:
        entry["adequacy"] = fit.to_dict()
    entry["geometry_allowance"] = allowance
    entry["warnings"] = messages(warnings)
    content["registration"] = entry
    return Result(content, result.design, tuple(warnings), summary, notes=notes)


def _register_points(result: Result, m: PointMeasurements, source: str, noise: Noise) -> Result:
    check_not_a_plan(m.metadata, source)
    choice, kind = _weighting(
        resolve_point_noise(m, str(metadata_path(source)), *noise.sigmas), noise, m.metadata,
        result,
    )  # fmt: skip
    design = result.design.ups_geometry("register")
    targets = result.design.require_targets(TARGETS_NEEDED)
    variances = geometry_variances(result.content, result.design.source)
    reg = register_points(design, targets, m, choice.noise, source)
    reg = with_share(design, targets, m, reg, "tracker", choice.noise, variances)
    content = _carried(result)
    content["base_in_tracker"] = reg.base_in_tracker.to_dict()
    content["frame"] = "tracker"
    if reg.whitened is None or reg.share is None:
        raise CalibError(f"{source}: the registration gave no whitened residuals")
    stated = not (choice.assumed or choice.estimate or choice.noise is ASSUMED_POINT_NOISE)
    fit = holdout_adequacy(reg.whitened, N_TRACKER, reg.share) if stated else None
    line = standing_out_line(
        reg.whitened, reg.residuals, N_TRACKER, point_label, "residual", reg.share
    )
    warnings = _repeats(repeated_rows_warnings(_point_rows(m), REPEATS_REGISTER))
    warnings += _register_warnings(fit, line, "point", stated)
    entry = {"measurements": source, **reg.to_dict(), "noise": choice.origin, ORIGIN_KEY: kind}
    del entry["base_in_tracker"]
    summary = (
        f"registered the tracker of {len(m)} poses with the geometry and targets of "
        f"{result.design.source} fixed: point residual RMS {reg.rms * 1e6:.4g} um\n"
        f"{_describe(fit, choice.origin)}"
    )
    notes = _notes(choice, kind)
    return _registered(result, content, entry, fit, reg.share.allowance, warnings, summary, notes)


def _fit_text(fit: Adequacy | None, origin: str) -> str:
    if fit is None:
        return f"held-out model adequacy not tested: {origin}"
    return f"held-out {fit.describe()}"


def _report(
    source: str,
    frame: Frame,
    parts: tuple[Holdout | None, Holdout] | tuple[PointRegistration | None, PointRegistration],
    fit: Adequacy | None,
    warnings: list[WarningRecord],
    table: str,
    weighting: tuple[Any, str],
) -> Report:
    """The validation JSON object, its warnings and the printed table and adequacy line."""
    before, after = parts
    content: dict[str, Any] = {
        "measurements": source,
        "frame": frame.value,
        "after": after.to_dict(),
    }
    if before is not None:
        content["before"] = before.to_dict()
    if fit is not None:
        content["adequacy"] = fit.to_dict()
    content["geometry_allowance"] = (after.share or EXACT).allowance
    content["warnings"] = messages(warnings)
    choice, kind = weighting
    content.update(choice.noise.to_metadata(), noise_origin=kind)
    summary = table + "\n" + _fit_text(fit, choice.origin)
    return Report(content, tuple(warnings), summary, notes=_notes(choice, kind))


@pinned
def validate(
    result: Result,
    held: Data | Measurements | PointMeasurements,
    nominal: Design | geometry.Design | None = None,
    frame: Frame | str = Frame.BASE,
    noise: Noise | None = None,
) -> Report:
    """`calib validate`: held-out residuals after (result) and before (nominal, if given).

    Args:
        result: the calibration (calib.estimation.paper, or calib.read_result of its file).
        held: poses the identification did not see (calib.read_measurements).
        nominal: the nominal design (adds the "before" figures), or None.
        frame: the frame `held` is measured in; "tracker": the frames are re-registered
            to each geometry.
        noise: the noise to weight by (None: the sidecar's, else an assumed tracker).
    """
    where, held = as_frame(frame), as_data(held)
    nominal = None if nominal is None else as_design(nominal)
    given = _given(noise, "validation")
    if isinstance(held.values, PointMeasurements):
        return _validate_points(result, held.values, held.source, nominal, where, given)
    m, source = held.values, held.source
    check_not_a_plan(m.metadata, source)
    choice, kind = _weighting(
        resolve_noise(m, str(metadata_path(source)), *given.sigmas), given, m.metadata, result
    )
    if not isinstance(result.design.geometry, geometry.Design):  # PUS, RSS
        before, after = chain_holdouts(
            result.design.geometry, result.content, None if nominal is None else
            nominal.geometry, m, where.value, choice.noise, source,
        )  # fmt: skip
    else:
        variances = geometry_variances(result.content, result.design.source)
        applied_design = result.design.geometry
        applied = with_terms_applied(
            applied_design, result.design.terms, result.design.settings, m, where.value, source
        )
        after = evaluate(applied_design, applied, where.value, choice.noise, source, variances)
        before = None
        if nominal is not None:
            before = evaluate(
                nominal.ups_geometry("validate"), m, where.value, choice.noise, source
            )
    regist = ", frames re-registered to each geometry" if where is Frame.TRACKER else ""
    title = f"held-out validation on {len(m)} poses of {source}{regist}"
    stated = not choice.assumed and choice.noise is not ASSUMED_NOISE
    fit, warnings = validate_warnings(before, after, where.value, stated)
    warnings = [*_repeats(duplicate_warnings(m, REPEATS_VALIDATE)), *warnings]
    table = format_holdout(before, after, title)
    return _report(source, where, (before, after), fit, warnings, table, (choice, kind))


def _validate_points(
    result: Result,
    m: PointMeasurements,
    source: str,
    nominal: Design | None,
    frame: Frame,
    noise: Noise,
) -> Report:
    check_not_a_plan(m.metadata, source)
    choice, kind = _weighting(
        resolve_point_noise(m, str(metadata_path(source)), *noise.sigmas), noise, m.metadata,
        result,
    )  # fmt: skip
    design = result.design.ups_geometry("validate")
    targets = result.design.require_targets(TARGETS_NEEDED)
    after = evaluate_points(design, targets, m, frame.value, choice.noise, source)
    variances = geometry_variances(result.content, result.design.source)
    after = with_share(design, targets, m, after, frame.value, choice.noise, variances)
    before = None
    if nominal is not None:
        before = evaluate_points(
            nominal.ups_geometry("validate"), nominal.require_targets(TARGETS_NEEDED), m,
            frame.value, choice.noise, source,
        )  # fmt: skip
    regist = ", tracker re-registered to each geometry" if frame is Frame.TRACKER else ""
    title = f"held-out validation on {len(m)} poses of {source}{regist}"
    stated = not choice.assumed and choice.noise is not ASSUMED_POINT_NOISE
    fit, warnings = validate_warnings(before, after, frame.value, stated)
    warnings = [*_repeats(repeated_rows_warnings(_point_rows(m), REPEATS_VALIDATE)), *warnings]
    table = format_point_holdout(before, after, title)
    return _report(source, frame, (before, after), fit, warnings, table, (choice, kind))
