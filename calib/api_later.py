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

import dataclasses
from typing import Any

from calib.api_registration import (
    TARGETS_NEEDED,
    point_registration,
    pose_registration,
)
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
from calib.errors import InputError
from calib.estimation.chain_model import ChainObservations
from calib.estimation.chain_points import ChainPointObservations
from calib.estimation.geometry_share import EXACT
from calib.estimation.held_out import HeldOut
from calib.estimation.noise_source import (
    N,
    NoiseChoice,
    NoiseComponents,
    campaign_noise,
    resolve_noise,
)
from calib.estimation.point_problem import PointObservations
from calib.estimation.point_procedure import POINT_NOISE
from calib.estimation.pose_model import PoseObservations
from calib.estimation.procedure import POSE_NOISE
from calib.estimation.terms_apply import (
    with_chain_terms_applied,
    with_point_terms_applied,
    with_terms_applied,
)
from calib.estimation.validation import (
    HeldOutModel,
    evaluate,
    geometry_variances,
    holdout_adequacy,
    standing_out_line,
    validate_warnings,
)
from calib.mechanism import design as geometry
from calib.mechanism.chains.kinds import chains_of, reported_actuator_unit
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import as_model
from calib.observations.noise import ORIGIN_KEY
from calib.observations.plausibility import (
    check_not_a_plan,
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
# What rows repeated exactly do to each command's figures
# (calib.observations.plausibility.duplicate_warnings).
REPEATS_VALIDATE = "narrow the held-out test"
REPEATS_REGISTER = "narrow the registration's test"


def _repeats(rows_warnings: tuple[str, ...]) -> list[WarningRecord]:
    return list(records(WarningCode.DUPLICATE_ROWS, rows_warnings))


def _weighting(
    resolved: NoiseChoice[N], given: Noise, metadata: Any, result: Result
) -> tuple[NoiseChoice[N], str]:
    """The noise a later campaign is weighed by and its "noise_origin": the options', the
    campaign sidecar's, else the result's own stated noise (calib.estimation.noise_source),
    else the assumed tracker."""
    unit = _encoder_unit(result)
    return campaign_noise(
        resolved, given.sigmas, metadata, result.content, result.design.source, unit
    )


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
    m, source = data.values, data.source
    check_not_a_plan(m.metadata, source)
    m = _terms_applied(result, m, Frame.TRACKER, source)
    components = _components(m, result)
    resolved = resolve_noise(components, m, m.metadata, str(metadata_path(source)), given.sigmas)
    choice, kind = _weighting(resolved, given, m.metadata, result)
    variances = geometry_variances(result.content, result.design.source)
    model = _judged_model(result, variances)
    obs = _campaign(result.design, m, model, choice.noise, Frame.TRACKER, source)
    if isinstance(m, PointMeasurements):
        reg = point_registration(result, obs, variances)
    else:
        reg = pose_registration(result, obs, variances)
    content = _carried(result)
    content.update(reg.frames)
    content["frame"] = "tracker"
    # With assumed noise nothing is tested (the rule of validate and identify).
    stated = not (choice.assumed or choice.estimate or choice.noise is components.assumed)
    fit = holdout_adequacy(reg.whitened, reg.unknowns, reg.share) if stated else None
    line = standing_out_line(
        reg.whitened, reg.residuals, reg.unknowns, reg.label, "residual", reg.share
    )
    warnings = _repeats(repeated_rows_warnings(m.data_rows(), REPEATS_REGISTER))
    warnings += _register_warnings(fit, line, reg.what, stated)
    entry: dict[str, Any] = {
        "measurements": source,
        **reg.figures,
        "noise": choice.origin,
        ORIGIN_KEY: kind,
    }
    if fit is not None:
        entry["adequacy"] = fit.to_dict()
    entry["geometry_allowance"] = reg.share.allowance
    entry["warnings"] = messages(warnings)
    content["registration"] = entry
    summary = f"{reg.head}\n{_describe(fit, choice.origin)}"
    notes = _notes(choice, kind)
    return Result(content, result.design, tuple(warnings), summary, notes=notes)


def _fit_text(fit: Adequacy | None, origin: str) -> str:
    if fit is None:
        return f"held-out model adequacy not tested: {origin}"
    return f"held-out {fit.describe()}"


def _report(
    source: str,
    frame: Frame,
    parts: tuple[HeldOut | None, HeldOut],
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


Campaign = Measurements | PointMeasurements


def _components(m: Campaign, result: Result) -> NoiseComponents[Any, Any]:
    """The instrument's noise model (calib.estimation.noise_source.NoiseComponents), its
    sentences giving the encoder sigma in the result's actuator unit."""
    components = POINT_NOISE if isinstance(m, PointMeasurements) else POSE_NOISE
    return dataclasses.replace(components, encoder_unit=_encoder_unit(result))


def _encoder_unit(result: Result) -> str:
    """The unit reports give the result's actuator sigma in (um; urad for RSS motors)."""
    geometry_of = result.design.geometry
    if isinstance(geometry_of, geometry.Design):
        return reported_actuator_unit("UPS")
    return reported_actuator_unit(chains_of(geometry_of).architecture)


def _campaign(
    design: Design, m: Campaign, model: int | None, noise: Any, frame: Frame, source: str
) -> HeldOutModel[Any, HeldOut]:
    """The observation model of a later campaign at `design`, the geometry it judges
    (with the parameter model `model`; None: the architecture's smallest): where the data,
    read by their header, and the geometry's architecture choose the instrument."""
    tracker = frame is Frame.TRACKER
    if not isinstance(design.geometry, geometry.Design):  # PUS, RSS
        chains = chains_of(design.geometry, model)
        if isinstance(m, PointMeasurements):
            targets = design.require_targets(TARGETS_NEEDED)
            return ChainPointObservations(chains, m, noise, targets, tracker, source)
        return ChainObservations(chains, m, noise, tracker, source)
    model = 36 if model is None else as_model(model)
    if isinstance(m, PointMeasurements):
        targets = design.require_targets(TARGETS_NEEDED)
        return PointObservations(
            design.ups_geometry("validate"), m, model, noise, targets, tracker, source
        )
    return PoseObservations(design.ups_geometry("validate"), m, model, noise, tracker, source)


def _judged_model(result: Result, variances: tuple[int, Any, Any] | None) -> int | None:
    """The result's parameter model: its std's for UPS (none: the joints, 36), its
    `model` field for PUS and RSS (none: the architecture's smallest)."""
    if isinstance(result.design.geometry, geometry.Design):
        return 36 if variances is None else variances[0]
    model = result.content.get("model")
    return None if model is None else int(model)


def _nominal_model(nominal: Design, model: int | None) -> int | None:
    """The nominal judged with the joints alone (UPS: its offsets and scales are its own
    geometry), a chain nominal with the result's model (its drive scales nominal)."""
    return 36 if isinstance(nominal.geometry, geometry.Design) else model


def _check_architecture(nominal: Design, result: Result) -> None:
    """InputError when the nominal is of another architecture than the result."""
    found, given = result.design.geometry, nominal.geometry
    if type(given) is not type(found):
        theirs, ours = (
            "UPS" if isinstance(d, geometry.Design) else chains_of(d).architecture
            for d in (given, found)
        )
        raise InputError(f"--nominal: its architecture {theirs} is not the result's {ours}")


def _terms_applied(result: Result, m: Campaign, frame: Frame, source: str) -> Campaign:
    """The campaign's encoders corrected by the result's identified terms."""
    d = result.design
    if not isinstance(d.geometry, geometry.Design):
        return with_chain_terms_applied(d.terms, d.settings, m, source)
    if isinstance(m, PointMeasurements):
        return with_point_terms_applied(d.geometry, d.terms, d.settings, m, source)
    return with_terms_applied(d.geometry, d.terms, d.settings, m, frame.value, source)


@pinned
def validate(
    result: Result,
    held: Data | Measurements | PointMeasurements,
    nominal: Design | geometry.Design | PusDesign | RssDesign | None = None,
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
    m, source = held.values, held.source
    check_not_a_plan(m.metadata, source)
    components = _components(m, result)
    resolved = resolve_noise(components, m, m.metadata, str(metadata_path(source)), given.sigmas)
    choice, kind = _weighting(resolved, given, m.metadata, result)
    variances = geometry_variances(result.content, result.design.source)
    model = _judged_model(result, variances)
    applied = _terms_applied(result, m, where, source)
    after = evaluate(
        _campaign(result.design, applied, model, choice.noise, where, source), variances
    )
    before = None
    if nominal is not None:
        _check_architecture(nominal, result)
        before = evaluate(
            _campaign(nominal, m, _nominal_model(nominal, model), choice.noise, where, source)
        )
    regist = (
        f", {after.registered} re-registered to each geometry" if where is Frame.TRACKER else ""
    )
    title = f"held-out validation on {len(m)} poses of {source}{regist}"
    stated = not choice.assumed and choice.noise is not components.assumed
    fit, warnings = validate_warnings(before, after, where.value, stated)
    repeats = repeated_rows_warnings(m.data_rows(), REPEATS_VALIDATE)
    warnings = [*_repeats(repeats), *warnings]
    table = after.table(before, title)
    return _report(source, where, (before, after), fit, warnings, table, (choice, kind))
