"""calib as a library: read the files, identify, validate, re-register, plan.

    import calib
    nominal = calib.read_design("nominal.json")
    data = calib.read_measurements("cal.csv")       # pose or point data, by the header
    result = calib.identify(nominal, data, model=48, frame="tracker")
    result.to_json("result.json")                   # what `calib identify --out` writes

Each function is what the command of the same name does (calib.cli.main is a thin layer over
them: the same inputs give the same files, byte for byte). Bad input raises a
calib.CalibError subclass whose message names the file, field or row; warnings are typed
records on what is returned (`result.warnings`), never only text on a stream.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from calib.api_later import register, validate
from calib.api_types import (
    Data,
    Design,
    Frame,
    Method,
    Noise,
    ParameterModel,
    Result,
    Tracker,
    UpsDesign,
    as_data,
    as_design,
    as_frame,
    as_method,
    as_parameter_model,
    as_tracker,
)
from calib.cli.plan import out_paths, plan_covariates, plan_metadata, plan_noise, plan_options
from calib.cli.plan_args import DEFAULT_ROTATION
from calib.errors import InputError
from calib.estimation.chain_point_procedure import identify_chain_points
from calib.estimation.chain_procedure import architecture_name, identify_chain_measurements
from calib.estimation.point_procedure import (
    identify_point_measurements,
    resolve_point_noise,
)
from calib.estimation.procedure import identify_measurements, resolve_noise
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import TermModel
from calib.estimation.terms_procedure import identify_with_terms
from calib.files import design_json as geometry_io
from calib.files.chain_json import chain_design_from_dict
from calib.files.plan_csv import write_plan
from calib.files.textfile import csv_line, read_json
from calib.mechanism import design as geometry
from calib.mechanism.chains.kinds import reported_actuator_unit
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.terms import coefficients_from_dict, parse_terms, settings_from_dict
from calib.observations.plausibility import check_not_a_plan
from calib.observations.points import PointMeasurements, is_point_file, read_point_csv
from calib.observations.poses import Measurements, metadata_path, read_csv
from calib.planning.candidates import DEFAULT_MAX_CONDITION, DEFAULT_STROKE_MARGIN
from calib.planning.chain_information import plan_machine
from calib.planning.exchange import Criterion, ExchangeOptions
from calib.planning.poses import (
    Plan,
    PlanContext,
    PlanOptions,
    check_plan_size,
    plan_poses,
    planning_context,
)
from calib.planning.terms import DEFAULT_MIN_MOVE, term_plan_options
from calib.threads import pinned

__all__ = [
    "PlannedPoses",
    "identify",
    "plan",
    "read_design",
    "read_measurements",
    "read_result",
    "register",
    "validate",
]


def read_design(path: str | Path) -> Design:
    """A geometry JSON of any architecture (a nominal design, or a result used as one)
    with its targets."""
    return _design(read_json(path), str(path))


def _design(content: object, source: str) -> Design:
    geometry = chain_design_from_dict(content, source)
    targets = geometry_io.targets_from_dict(content, source)
    if not isinstance(content, dict):  # design_from_dict refuses it first
        raise InputError(f"{source}: expected a JSON object")
    settings = settings_from_dict(content, source)
    terms = coefficients_from_dict(content)
    return Design(geometry, None if targets is None else np.array(targets), source, settings, terms)


def read_measurements(path: str | Path, metadata: bool = True) -> Data:
    """A measurement CSV: point data when the header has `x1` and no `qw`, else poses.

    The sidecar `<name>.meta.json` (its noise among the metadata) is read with it unless
    `metadata` is False; a malformed sidecar raises calib.SidecarError.
    """
    source = str(path)
    if is_point_file(source):
        return Data(read_point_csv(source, metadata), source)
    return Data(read_csv(source, metadata), source)


def read_result(path: str | Path) -> Result:
    """A result JSON written by `calib identify` or `calib register` (or Result.to_json)."""
    content = read_json(path)
    design = _design(content, str(path))  # a geometry object, or InputError naming the field
    return Result(dict(content), design)


NoiseArgument = Noise | None | Literal["estimate"]


def _noise(noise: NoiseArgument) -> Noise:
    if noise is None:
        return Noise()
    if isinstance(noise, Noise):
        return noise
    if noise == "estimate":
        return Noise(estimate=True)
    raise InputError(f"noise: expected calib.Noise(...), None or 'estimate', got {noise!r}")


@pinned
def identify(
    nominal: Design | geometry.Design | PusDesign | RssDesign,
    data: Data | Measurements | PointMeasurements,
    model: ParameterModel | int = ParameterModel.JOINTS,
    frame: Frame | str = Frame.BASE,
    method: Method | str = Method.GLS,
    noise: NoiseArgument = None,
    terms: str | Sequence[str] | None = None,
) -> Result:
    """`calib identify`: the geometry (and in the tracker frame the frames) from `data`.

    Args:
        nominal: the nominal design (read_design); point data need its targets.
        data: the calibration campaign (read_measurements).
        model: 36 (joints), 42 (+ leg offsets), 48 (+ leg scales) for UPS; 54 (joints,
            rail directions, rod lengths), 60 (+ drive scales) for PUS; 66 for RSS
            (DESIGN.md "Other architectures"; PUS and RSS: pose or point data, the terms
            thermal and backlash as actuator offsets, no compliance).
        frame: "base" (poses of the platform in the base frame) or "tracker" (in the
            tracker's own frame: base_in_tracker and marker_in_platform identified too).
        method: "gls" (efficient), "gls-robust" (rejects poses standing out), "paper".
        noise: calib.Noise (sigmas; None fields from the sidecar), None (all from the
            sidecar, else an assumed tracker) or "estimate" (from the residuals).
        terms: non-geometric terms identified too ("thermal", "backlash", "compliance",
            a comma-separated text or a sequence; calib.mechanism.terms), their covariates
            from the data's columns and the nominal's "temperature_ref" and "load".
    Returns the Result: `to_json` writes the result file; `warnings` say when the data do
    not fit the model.
    """
    kind, where, how = as_parameter_model(model), as_frame(frame), as_method(method)
    nominal, data, request = as_design(nominal), as_data(data), _noise(noise)
    source, side = data.source, str(metadata_path(data.source))
    modelled = parse_terms(terms)
    if not isinstance(nominal.geometry, UpsDesign):
        found = _identify_chains(nominal, data, kind, where, how, request, modelled)
    elif kind > ParameterModel.SCALES:
        raise InputError(
            f"model: {int(kind)} does not fit the nominal's architecture UPS "
            f"({nominal.source}); UPS takes --model 36, 42 or 48"
        )
    elif isinstance(data.values, PointMeasurements):
        targets = nominal.require_targets("point measurements need the nominal target positions")
        point_choice = resolve_point_noise(data.values, side, *request.sigmas, request.estimate)
        found = identify_point_measurements(
            nominal.geometry, targets, data.values, kind.literal, how.value, point_choice,
            source, where.value, TermModel(modelled, nominal.settings) if modelled else None,
            nominal.settings,
        )  # fmt: skip
    else:
        check_not_a_plan(data.values.metadata, source)
        choice = resolve_noise(data.values, side, *request.sigmas, request.estimate)
        if modelled:
            found = identify_with_terms(
                nominal.geometry, data.values, kind.literal, how.value, choice,
                TermModel(modelled, nominal.settings), source, where.value,
            )  # fmt: skip
        else:
            found = identify_measurements(
                nominal.geometry, data.values, kind.literal, how.value, choice, source,
                where.value, nominal.settings,
            )  # fmt: skip
    identified = Design(
        found.design, found.targets, "the identification result",
        found.term_settings or nominal.settings, found.terms,
    )  # fmt: skip
    summary = _identify_summary(found, how, request.estimate)
    return Result(found.to_dict(), identified, found.warnings, summary, found)


def _identify_chains(
    nominal: Design,
    data: Data,
    kind: ParameterModel,
    where: Frame,
    how: Method,
    request: Noise,
    modelled: tuple[str, ...],
) -> IdentificationResult[Any]:
    """identify() for a PUS or RSS nominal: pose or point data, with thermal and
    backlash terms if asked (compliance refused by name)."""
    geometry_of = nominal.geometry
    if isinstance(geometry_of, UpsDesign):
        raise InputError(f"{nominal.source}: not a PUS or RSS geometry")
    arch = architecture_name(geometry_of)
    terms = TermModel(modelled, nominal.settings) if modelled else None
    if isinstance(data.values, PointMeasurements):
        targets = nominal.require_targets("point measurements need the nominal target positions")
        side = str(metadata_path(data.source))
        points = resolve_point_noise(
            data.values, side, *request.sigmas, request.estimate, reported_actuator_unit(arch)
        )
        return identify_chain_points(
            geometry_of, targets, data.values, int(kind), how.value, points, data.source,
            where.value, nominal.source, nominal.settings, terms,
        )  # fmt: skip
    check_not_a_plan(data.values.metadata, data.source)
    side = str(metadata_path(data.source))
    unit = reported_actuator_unit(arch)
    choice = resolve_noise(data.values, side, *request.sigmas, request.estimate, unit)
    return identify_chain_measurements(
        geometry_of, data.values, int(kind), how.value, choice, data.source, where.value,
        nominal.source, nominal.settings, terms,
    )  # fmt: skip


def _identify_summary(result: IdentificationResult, method: Method, estimate: bool) -> str:
    lines = [] if method is Method.PAPER else [result.notes[0]]
    if result.adequacy is not None and estimate:
        lines.append(
            "model adequacy: not tested (the noise was estimated from these residuals, so "
            "chi-square / dof is 1 by construction); the per-leg trend test checks the model"
        )
    elif result.adequacy is not None:
        lines.append(result.adequacy.describe())
    if result.outliers:
        rows = ", ".join(str(csv_line(k)) for k in result.outliers)
        lines.append(f"outlier poses rejected (their file lines): {rows}")
    return "\n".join([*lines, result.describe()])


@dataclass(frozen=True, eq=False)
class PlannedPoses:
    """The plans of `plan`, one per size, and their planning context.

    Attributes:
        plans: per size, the poses (base frame), the exchange and what they buy
            (calib.planning.poses.Plan).
        context: the candidates, box and options planned with.
        nominal: the design planned for.
    """

    plans: tuple[Plan, ...]
    context: PlanContext
    nominal: Design

    def to_csv(self, path: str | Path) -> list[Path]:
        """Write the plan CSV(s) and sidecars as `calib plan --out PATH` does; the paths."""
        sizes = [p.size for p in self.plans]
        written: list[Path] = []
        for plan, target in zip(self.plans, out_paths(str(path), sizes), strict=True):
            meta = plan_metadata(self.context, plan)
            covariates = plan_covariates(plan)
            written += write_plan(target, self.nominal.geometry, plan.poses, meta, covariates)
        return written


@pinned
def plan(
    nominal: Design | geometry.Design | PusDesign | RssDesign,
    poses: int | Sequence[int],
    model: ParameterModel | int | None = None,
    frame: Frame | str = Frame.BASE,
    tracker: Tracker | str = Tracker.POSE,
    criterion: Criterion = "d",
    noise: Noise | None = None,
    translation: float | None = None,
    rotation: float = DEFAULT_ROTATION,
    seed: int = 0,
    *,
    stroke_margin: float = DEFAULT_STROKE_MARGIN,
    max_condition: float = DEFAULT_MAX_CONDITION,
    candidates: int = PlanOptions.candidates,
    validation: int = PlanOptions.validation,
    random_sets: int = PlanOptions.random_sets,
    restarts: int = ExchangeOptions.restarts,
    terms: str | Sequence[str] | None = None,
    payload_levels: Sequence[float] = (),
    min_move: float = DEFAULT_MIN_MOVE,
) -> PlannedPoses:
    """`calib plan --poses K[,K...]`: K calibration poses (per size) and what they buy.

    Args:
        nominal: the design (read_design; a point tracker needs its targets), of any
            architecture: a PUS or RSS machine plans for a pose tracker, no terms,
            through its chain observation model (calib.planning.chain_information).
        poses: the number of poses, or several sizes (the "how many poses" table).
        model: the parameters planned for (None: the architecture's smallest, 36, 54
            or 66).
        criterion: "d" (D-optimal on the parameters) or "a" (A-optimal on the predicted
            pose error). noise: the sigmas planned for (None fields: the assumed tracker's).
        translation: box half-width about home [m] (None: 0.4 of the stroke; PUS and
            RSS: 0.3 of the platform radius).
        rotation: box half-width of each rotation-vector component [rad].
        seed: the seed of every random draw.
        stroke_margin, max_condition, candidates, validation, random_sets, restarts: as
            `calib plan`'s options of the same names (calib.cli.plan.plan_options).
        terms, payload_levels, min_move: the non-geometric terms covered ("backlash",
            "compliance"; thermal is refused) as `--terms`, `--payload-levels` and
            `--min-move` (calib.planning.terms; the load is the nominal's).
    """
    sizes = (poses,) if isinstance(poses, int) else tuple(poses)
    nominal = as_design(nominal)
    where, what = as_frame(frame), as_tracker(tracker)
    kind = None if model is None else int(as_parameter_model(model))
    machine = plan_machine(nominal.geometry, kind, nominal.source)
    planned = (kind or 36) if isinstance(machine, geometry.Design) else machine.model
    weights = plan_noise(what.value, *(Noise() if noise is None else noise).sigmas)
    settings = plan_options(
        machine, nominal.source, weights, translation=translation, rotation=rotation,
        model=planned, frame=where.value, tracker=what.value, criterion=criterion,
        seed=seed, stroke_margin=stroke_margin, max_condition=max_condition,
        candidates=candidates, validation=validation, random_sets=random_sets,
        restarts=restarts,
        terms=term_plan_options(terms, nominal.settings, nominal.source, payload_levels, min_move),
    )  # fmt: skip
    targets = None
    if what is Tracker.POINTS and isinstance(machine, geometry.Design):  # chains: refused
        targets = nominal.require_targets("a point tracker needs the nominal target positions")
    context = planning_context(machine, settings, targets=targets)
    for k in sizes:
        check_plan_size(context, k)  # every size before the first exchange
    return PlannedPoses(tuple(plan_poses(context, k) for k in sizes), context, nominal)
