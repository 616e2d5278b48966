"""The measuring campaign of one run: the machine drawn, measured, identified, its files.

Both trackers go through here (bench.run.experiment orchestrates): a pose tracker's measurements
(calib.observations.poses) or a point tracker's (calib.observations.points), identified by
exactly what `python -m calib identify` runs on the run's files (calib.estimation.procedure or
calib.estimation.point_procedure, the noise from the file's metadata), and written in the formats of
DESIGN.md: the measurement CSV and sidecar, and the nominal geometry JSON, which for a
point tracker carries the reflectors' nominal positions under `"targets"` (what the user
believes, never where they are).

With a plan the campaign's calibration poses are the plan's: `read_plan`
reads a plan CSV and checks every row against the run's nominal design, `plan_in_run`
plans them (calib.planning.poses), and `predict` gives the planner's figures for the poses
commanded (calib.planning.poses.evaluate_poses), for the run to set beside what it achieved.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.run.config import MEASUREMENT_SEEDS, RunConfig
from bench.run.paths import RunPaths
from bench.run.planned import PlannedPoses, PlanTrace, planned_in_run
from bench.sim.points import measure_points
from bench.sim.real import HiddenFrames, PointTargets, RealPlatform
from bench.sim.session import Session, Settled
from calib.errors import InputError, WorkspaceError
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.point_procedure import (
    ASSUMED_POINT_NOISE,
    identify_point_measurements,
    resolve_point_noise,
)
from calib.estimation.procedure import identify_measurements, resolve_noise
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import TermModel
from calib.estimation.terms_procedure import identify_with_terms
from calib.files.atomic import atomic_write_text
from calib.files.design_json import design_to_dict
from calib.files.plan_csv import METADATA_KEY
from calib.files.textfile import csv_line
from calib.mechanism.chains.fk import forward_kinematics as chain_forward_kinematics
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import ACTUATOR_UNITS
from calib.mechanism.design import Design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import pose_error, quat_to_matrix
from calib.mechanism.terms import TermSettings, parse_terms
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from calib.observations.poses import Measurements, metadata_path, read_csv, write_csv
from calib.planning.candidates import PoseBox, PoseSet
from calib.planning.poses import (
    Evaluation,
    PlanOptions,
    evaluate_poses,
    plan_poses,
    planning_context,
)

AnyMeasurements = Measurements | PointMeasurements
_SOURCE = "measurement metadata"
# A plan's q columns are the nominal IK of its poses at repr precision (calib.files.plan_csv):
# recomputed they agree to ~1e-16 m. 1e-7 m also admits a file written with 7 decimals
# of a metre, and is far below what another nominal design changes (mm-level joints).
PLAN_Q_TOLERANCE = 1e-7  # [m]
# The nominal FK of a planned pose's commands, started at home as the bench starts, must
# land on the pose; a pose of another assembly mode lies centimetres away.
_REACH_TOLERANCE = 1e-6  # [m, rad]


def draw_platform(config: RunConfig, seeds: dict[str, int], nominal: Design) -> RealPlatform:
    """The real machine of a run: hidden design, frames (tracker frame), reflectors (points).

    A point tracker measures no target frame: its marker_in_platform is the identity, so
    the truth's frames are what a point identification reports (calib.estimation.point_procedure).
    """
    frames = None
    if config.frame == "tracker":
        frames = HiddenFrames().draw(nominal, np.random.default_rng(seeds["frames"]))
        if config.tracker == "points":
            frames = Frames(frames.base_in_tracker, Transform.identity())
    targets = None
    if config.tracker == "points":
        rng = np.random.default_rng(seeds["targets"])
        targets = config.hidden_targets.draw(nominal, rng)
    return RealPlatform.from_seed(nominal, seeds["hidden"], config.hidden_errors, frames, targets)


def measure(
    session: Session, settled: Settled, config: RunConfig, seeds: dict[str, int]
) -> AnyMeasurements:
    """The tracker's and encoders' readings of the settled calibration poses (noise seed
    from `seeds`); the metadata keeps the seeds a real file could know (MEASUREMENT_SEEDS)."""
    known = {"seeds": {k: seeds[k] for k in MEASUREMENT_SEEDS}}
    if config.tracker == "points":
        m = measure_points(
            settled, config.point_tracker, config.encoder, seeds["noise"], session.metadata()
        )
        return PointMeasurements(m.points, m.encoders, {**m.metadata, **known})
    pose = session.measure_settled(settled, config.pose_tracker, config.encoder, seeds["noise"])
    return Measurements(pose.positions, pose.quaternions, pose.encoders, {**pose.metadata, **known})


def identify(
    nominal: Design,
    measurements: AnyMeasurements,
    config: RunConfig,
    targets: PointTargets | None = None,
) -> IdentificationResult:
    """What `python -m calib identify` does on the run's files, the noise from the metadata.

    `targets`: the reflectors, of which the identification sees the nominal positions only.
    """
    model = config.calib_model
    if isinstance(measurements, PointMeasurements):
        if targets is None:
            raise ValueError("identify: point measurements need the nominal targets")
        choice = resolve_point_noise(measurements, _SOURCE)
        return identify_point_measurements(
            nominal, np.array(targets.nominal), measurements, model, config.method, choice,
            _simulated(config), config.frame,
        )  # fmt: skip
    noise = resolve_noise(measurements, _SOURCE)
    if config.terms:
        terms = TermModel(parse_terms(config.terms), config.term_settings)
        return identify_with_terms(
            nominal, measurements, model, config.method, noise, terms, _simulated(config),
            config.frame,
        )  # fmt: skip
    return identify_measurements(
        nominal, measurements, model, config.method, noise, _simulated(config), config.frame
    )


def _simulated(config: RunConfig) -> str:
    """What the identification's messages name: the run's data, by the noise that made them
    (no file is written before the end)."""
    return f"the simulated measurements (--noise-pos {config.noise_pos:g} m)"


def write_inputs(
    files: RunPaths,
    measurements: AnyMeasurements,
    nominal: Design,
    targets: PointTargets | None,
    settings: TermSettings | None = None,
) -> None:
    """The measurement CSV (+ sidecar) and the nominal geometry JSON, each atomically; with
    covariates the terms' `settings` (reference temperature, load) in the nominal."""
    if isinstance(measurements, PointMeasurements):
        write_point_csv(measurements, files.measurements)
    else:
        write_csv(measurements, files.measurements)
    doc = design_to_dict(nominal)
    if isinstance(measurements, Measurements) and measurements.covariates is not None:
        doc.update((settings or TermSettings()).to_dict())
    if targets is not None:
        doc["targets"] = targets.nominal.tolist()
    atomic_write_text(files.nominal, json.dumps(doc, indent=2) + "\n")


def read_plan(path: str | Path, nominal: Design | ChainSet) -> PlannedPoses:
    """The poses of a plan CSV (DESIGN.md "Pose plan CSV") and its sidecar, checked.

    Refused, naming the file and the row's line: a row whose q columns are not the
    nominal inverse kinematics of its pose (a plan for another nominal design), a command
    outside the stroke, a pose the nominal forward kinematics from home does not reach;
    a sidecar without the "plan" key (a measurement file), or whose pose count or trace
    does not fit. `nominal` a chain set (PUS, RSS): its q in m or rad, checked alike.
    """
    m = read_csv(path)  # its errors name the file and line
    side = metadata_path(path)
    if m.metadata and METADATA_KEY not in m.metadata:
        raise InputError(f"{side}: no {METADATA_KEY!r} key: {path} is not a plan (measurements?)")
    settings = dict(m.metadata.get(METADATA_KEY) or {})
    p, R = m.positions, m.rotations
    if isinstance(nominal, Design):
        q, unit = inverse_kinematics(nominal, p, R), "m"
    else:  # an unreachable pose's NaN commands differ from any q column
        q, unit = (
            nominal.inverse_kinematics(p, R, strict=False),
            ACTUATOR_UNITS[nominal.architecture],
        )
    off = np.where(np.isfinite(q), np.abs(q - m.encoders), np.inf)
    for j, i in np.argwhere(off > PLAN_Q_TOLERANCE)[:1]:
        raise InputError(
            f"{path}: line {csv_line(j)}: q{i + 1} = {m.encoders[j, i]:.9g} {unit}, but the "
            f"nominal inverse kinematics of the row's pose gives {q[j, i]:.9g} {unit}: a plan "
            "made for another nominal design"
        )
    if nominal.stroke is not None:
        lo, hi = nominal.stroke
        for j, i in np.argwhere((q < lo) | (q > hi))[:1]:
            over = q[j, i] > hi
            limit = f"above stroke max {hi:g} {unit}" if over else f"below stroke min {lo:g} {unit}"
            raise WorkspaceError(
                f"{path}: line {csv_line(j)}: leg {i + 1} command {q[j, i]:.6g} {unit} {limit}"
            )
    if isinstance(nominal, Design):
        fk = forward_kinematics(nominal, q)
    else:
        fk = chain_forward_kinematics(nominal, q)
    miss = np.abs(pose_error(fk.positions, fk.rotations, p, R)).max(axis=1, initial=0.0)
    for j in np.flatnonzero(~fk.ok | ~(miss <= _REACH_TOLERANCE))[:1]:
        raise WorkspaceError(
            f"{path}: line {csv_line(j)}: not reachable from home: the nominal forward "
            "kinematics of its commands does not return to the pose (singular or in "
            "another assembly mode)"
        )
    declared = settings.get("poses", len(p))
    if declared != len(p):
        raise InputError(f"{side}: says {declared!r} poses, {path} has {len(p)} rows")
    trace = _sidecar_trace(side, settings.pop("trace", None), str(settings.get("criterion", "d")))
    return PlannedPoses(str(path), p, m.quaternions, settings, trace)


def _sidecar_trace(side: Path, rows: Any, kind: str) -> PlanTrace | None:
    """The trace of a plan's sidecar: [{"restart", "iteration", "criterion"}, ...] or None."""
    if rows is None:
        return None
    keys = ("restart", "iteration", "criterion")
    if not isinstance(rows, list) or not rows:
        raise InputError(f"{side}: {METADATA_KEY}.trace: expected a non-empty list")
    table = []
    for k, row in enumerate(rows):
        values = [row.get(key) if isinstance(row, dict) else None for key in keys]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            raise InputError(
                f"{side}: {METADATA_KEY}.trace[{k}]: expected numbers {', '.join(keys)}"
            )
        table.append(values)
    t = np.array(table, dtype=float)
    return PlanTrace(kind, t[:, 0].astype(np.int64), t[:, 1].astype(np.int64), t[:, 2])


def _run_noise(config: RunConfig) -> PoseNoise | PointNoise:
    """The run's sensor noise as the planner takes it (the encoders are ideal)."""
    if config.tracker == "points":
        return PointNoise(config.noise_pos, config.noise_dist)
    return PoseNoise(config.noise_pos, float(config.noise_rot or 0.0))


def _plan_noise(config: RunConfig) -> PoseNoise | PointNoise:
    """The run's noise for the planner; a noise-free run plans for the assumed tracker."""
    noise = _run_noise(config)
    if noise.can_weight:
        return noise
    return ASSUMED_POINT_NOISE if config.tracker == "points" else ASSUMED_NOISE


def _options(config: RunConfig, noise: PoseNoise | PointNoise, seed: int) -> PlanOptions:
    """Planner options: the run's workspace as the box, its model, frame and tracker."""
    ws = config.workspace
    return PlanOptions(
        box=PoseBox(ws.translation, ws.rotation), noise=noise, model=config.calib_model,
        frame=config.frame, tracker=config.tracker, seed=seed,
    )  # fmt: skip


def plan_in_run(
    config: RunConfig, poses: int, nominal: Design, targets: PointTargets | None, seed: int
) -> PlannedPoses:
    """`poses` (`config.plan_poses`) D-optimal poses (calib.planning.poses) over the run's
    workspace box, for its noise, model, frame (the planner's assumed tracker placement) and
    tracker."""
    options = _options(config, _plan_noise(config), seed)
    context = planning_context(
        nominal, options, targets=None if targets is None else targets.nominal
    )
    return planned_in_run(context, plan_poses(context, poses))


def write_run_plan(path: Path, nominal: Design, plan: PlannedPoses) -> None:
    """The plan made in the run as a plan CSV and sidecar (with its trace), for `--plan`."""
    meta: dict[str, Any] = dict(plan.settings)
    if plan.trace is not None:
        t = plan.trace
        meta["trace"] = [
            {"restart": int(r), "iteration": int(i), "criterion": float(c)}
            for r, i, c in zip(t.restart, t.iteration, t.criterion, strict=True)
        ]
    # The plan CSV of calib.files.plan_csv, written from the quaternions the run commanded (not
    # rebuilt from rotation matrices), so that `--plan` commands bit-identical poses.
    q = inverse_kinematics(nominal, plan.positions, quat_to_matrix(plan.quaternions))
    write_csv(Measurements(plan.positions, plan.quaternions, q, {METADATA_KEY: meta}), path)


@dataclass(frozen=True, eq=False)
class Prediction:
    """What the planner predicts for the poses commanded (calib.planning.poses.evaluate_poses).

    Attributes:
        evaluation: figures, random sets of the same size, observability, weakest
            directions, poses outside the box and limits.
        noise: the noise predicted for (the one the identification weights by).
        notes: what to know when comparing with the achieved figures.
    """

    evaluation: Evaluation
    noise: PoseNoise | PointNoise
    notes: tuple[str, ...]

    def lines(self, plan: PlannedPoses) -> list[str]:
        """The lines under the predicted/achieved table: the plan's source, the notes."""
        ev = self.evaluation
        out = [f"plan: {len(plan)} poses, {plan.source}; predicted for {self.noise.describe()}"]
        if ev.outside_box or ev.infeasible:
            out.append(
                f"{ev.outside_box} planned poses outside the run's workspace box, "
                f"{ev.infeasible} outside the planner's stroke margins or conditioning limit"
            )
        return out + list(self.notes)


def predict(
    config: RunConfig,
    nominal: Design,
    plan: PlannedPoses,
    measurements: AnyMeasurements,
    result: IdentificationResult,
    targets: PointTargets | None,
    seed: int,
) -> Prediction:
    """The planner's figures for the plan's poses, for the noise the identification
    weighted by, the run's model, frame and tracker, over the run's workspace box.

    With a pose tracker in its own frame the frames are the identified ones (as `calib
    plan --evaluate --poses-frame tracker` registers them from measurements).
    """
    notes: list[str] = []
    noise: PoseNoise | PointNoise
    if isinstance(measurements, PointMeasurements):
        noise = resolve_point_noise(measurements, _SOURCE).noise
    else:
        noise = resolve_noise(measurements, _SOURCE).noise
    if not _run_noise(config).can_weight:
        notes.append(f"noise-free run: predicted for the assumed {noise.describe()}")
    if config.method == "paper":
        notes.append("predicted: the efficient estimator's bound; method paper is unweighted")
    for key in ("model", "frame", "tracker"):
        made = plan.settings.get(key)
        if made is not None and made != getattr(config, key):
            notes.append(f"the plan was made for {key} {made}, the run uses {getattr(config, key)}")
    frames = result.frames if config.tracker == "pose" else None
    context = planning_context(
        nominal, _options(config, noise, seed), frames, None if targets is None else targets.nominal
    )
    poses = PoseSet(plan.positions, quat_to_matrix(plan.quaternions))
    return Prediction(evaluate_poses(context, poses, plan.source), noise, tuple(notes))
