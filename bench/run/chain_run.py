"""`bench run --architecture pus|rss`: one calibration experiment on a PUS or RSS machine.

The output rule checked first; measure (bench.measure.campaign: the chain session, the
tracker in the base frame, or standing in the room with `--frame tracker`), identify
from the files written, exactly as `calib identify --model M` does (calib's API), then
validate as bench.run.validation does for UPS: (a) the true actuators of fresh poses
turned into poses by FK through the nominal and the identified chains, (b) those poses
commanded on the bench through each model's IK and the poses reached, both against the
true poses in the gauge frames; the parameter errors against the truth in the gauge, in
the nominal's chart (lengths mm, directions and angles mrad, drive scales ppm), and the
frames' registration errors. Writes the CSV (+ sidecar), nominal, truth, result and
summary JSON beside --save's stem, and the Rerun recording (bench.recording.chain_scene:
rails or cranks in 3D, the table, iterations, residuals, validations, and planned
poses in the plan's tab as a UPS run's).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import calib
from bench.common.outputs import Output, check_folder, check_outputs, make_folder
from bench.measure.campaign import MeasurePaths, measure, sample_poses, write_campaign_files
from bench.recording.accuracy import chain_workspace_accuracy
from bench.recording.chain_scene import ChainPlanRecorder, ChainRecorder
from bench.recording.common import config_text
from bench.run.chain_points import (
    hidden_chain_targets,
    log_chain_targets,
    measure_chain_points,
    write_point_campaign,
)
from bench.run.chain_poses import calibration_poses, planned_arrays, planned_text
from bench.run.planned import PlannedPoses
from bench.run.record import record_plan
from bench.run.validation import (
    PoseErrors,
    Validation,
    bench_validation,
    format_validations,
    validation_figures,
)
from bench.sim.chain_parameters import GROUPS, Chains, group_of, in_chart, nominal_chains
from bench.sim.chain_real import ChainErrors, ChainPlatform
from bench.sim.chain_session import ChainSession
from bench.sim.gauge_truth import RegistrationErrors, TargetErrors
from bench.sim.points import PointTrackerModel
from bench.sim.real import HiddenFrames
from bench.sim.sensors import EncoderModel, TrackerModel
from calib.errors import InputError
from calib.estimation.chain_gauge import chain_gauge_transforms, chains_in_gauge
from calib.estimation.gauge import frames_in_gauge, poses_in_gauge
from calib.files.atomic import TEMPORARY_NAME_EXTRA, atomic_write_text, check_name_length
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import pose_error, quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements, metadata_path

Array = NDArray[np.float64]
# Seed keys of the run's streams beyond the campaign's (poses `seed`, noise `seed + 1`).
_VALIDATION_KEY = 2
_FRAMES_KEY = 3
# The accuracy map's half-width, of the platform radius: the calibration poses' reach.
ACCURACY_REACH = 0.1


@dataclass(frozen=True)
class ChainRunConfig:
    """A chain experiment (the `bench run` options it takes).

    Attributes:
        architecture: "PUS" or "RSS". model: 54 or 60 (PUS), 66 (RSS). method: gls,
        gls-robust or paper. seed: of the machine's errors, the poses and the noise.
        poses, validation: calibration and validation poses. noise_pos [m], noise_rot
        [rad]: the tracker's. joint_sigma [m], scale_sigma [-]: hidden errors.
        recording: the .rrd path naming every file. summary: the summary JSON, or None.
        frame: "base", or "tracker": the tracker stands in the room (bench.sim.real.
        HiddenFrames, seed key _FRAMES_KEY) and measures a target on the platform.
        plan: calibration poses from a plan CSV (bench.run.campaign.read_plan), else
        `pose_choice`: "planned" (D-optimal over the chains' box, bench.run.chain_poses)
        or "random" (bench.measure.campaign's +-10 % box).
        tracker: "pose", or "points": a laser tracker reads `targets` reflectors
        (bench.run.chain_points), their nominal positions off by `target_sigma` [m], with
        noise noise_pos + noise_dist * range per coordinate [m].
    """

    architecture: str
    model: int
    method: str = "gls"
    seed: int = 0
    poses: int = 50
    validation: int = 20
    noise_pos: float = 10e-6
    noise_rot: float = 50e-6
    joint_sigma: float = ChainErrors().joint_sigma
    scale_sigma: float = 0.0
    frame: str = "base"
    tracker: str = "pose"
    targets: int = 1
    target_sigma: float = 3e-3
    noise_dist: float = 0.0
    recording: Path = Path("recordings/run.rrd")
    summary: Path | None = None
    plan: PlannedPoses | None = None
    pose_choice: str = "planned"


def run_chain_experiment(config: ChainRunConfig) -> tuple[calib.Result, str, dict[str, Path]]:
    """Measure, identify, validate; the result, the table text and the files written."""
    nominal = nominal_chains(config.architecture, config.model)
    stem = config.recording.with_suffix("")
    paths = MeasurePaths.beside(stem.with_name(stem.name + ".csv"))
    files = {
        "measurements": paths.measurements, "sidecar": metadata_path(paths.measurements),
        "nominal": paths.nominal, "truth": paths.truth,
        "result": stem.with_name(stem.name + ".result.json"),
        "summary": config.summary or stem.with_name(stem.name + ".summary.json"),
        "recording": config.recording,
    }  # fmt: skip
    _check_outputs(files, config)
    errors = ChainErrors(joint_sigma=config.joint_sigma, scale_sigma=config.scale_sigma)
    frames = None
    if config.frame == "tracker":
        rng = np.random.default_rng([config.seed, _FRAMES_KEY])
        frames = HiddenFrames().draw(nominal.design, rng)
    reflectors = None
    if config.tracker == "points":
        reflectors = hidden_chain_targets(nominal, config.targets, config.target_sigma, config.seed)
    platform = ChainPlatform.from_seed(nominal, config.seed, errors, frames, reflectors)
    noise = PoseNoise(config.noise_pos, config.noise_rot, 0.0)
    planned = calibration_poses(
        nominal, config.plan, config.pose_choice, config.poses, noise, config.frame, config.seed
    )
    poses = None if planned is None else planned_arrays(planned)
    m = _measured(platform, config, paths, poses)
    found = calib.identify(
        calib.read_design(paths.nominal), calib.read_measurements(paths.measurements),
        model=config.model, method=config.method, frame=config.frame,
    )  # fmt: skip
    identified = chains_of(found.design.geometry, config.model)
    if not isinstance(identified, PusChains | RssChains):
        raise InputError(f"{files['result']}: the identification is not {config.architecture}")
    gauge = _gauge(platform)
    targets, validations = _validations(platform, identified, config, gauge)
    moved = frames is not None or reflectors is not None
    true_gauge = chains_in_gauge(platform.true, *gauge) if moved else platform.true
    theta_errors = _theta_errors(nominal, true_gauge, identified)
    params = _parameter_errors(nominal, theta_errors)
    table = format_validations(validations) + _parameter_table(params)
    table += planned_text(planned, params["lengths"]["after"]["rms"])
    figures: dict[str, Any] = {v.name: validation_figures(v) for v in validations}
    figures["parameters"] = params
    ident = found.identification
    if frames is not None and ident is not None and ident.frames is not None:
        registration = RegistrationErrors.of(
            ident.frames, frames_in_gauge(frames, *gauge), reflectors is not None
        )
        table += "\n" + registration.table()
        figures["registration"] = registration.figures()
    target_errors = None
    if reflectors is not None and ident is not None and ident.targets is not None:
        std = np.full_like(ident.targets, np.nan) if ident.target_std is None else ident.target_std
        true_targets = gauge[1].apply(reflectors.true)
        target_errors = TargetErrors.of(reflectors.nominal, ident.targets, true_targets, std)
        table += "\n" + target_errors.table()
        figures["targets"] = target_errors.figures()
    found.to_json(files["result"])
    _record(
        config, (platform, identified, true_gauge), found, table, (targets, validations),
        theta_errors, (m, target_errors, gauge[1]), planned,
    )  # fmt: skip
    summary = {
        "architecture": config.architecture, "model": config.model, "method": config.method,
        "frame": config.frame, "tracker": config.tracker, "seed": config.seed,
        "poses": config.poses,
        "calibration_poses": {"source": "random"} if planned is None else planned.to_dict(),
        "figures": figures, "recording": str(config.recording),
    }  # fmt: skip
    atomic_write_text(files["summary"], json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return found, table, files


def _measured(
    platform: ChainPlatform,
    config: ChainRunConfig,
    paths: MeasurePaths,
    commanded: tuple[Array, Array] | None,
) -> Measurements | PointMeasurements:
    """The calibration campaign of the pose or the point tracker, its files written;
    `commanded` the planned poses (n, 3) [m], (n, 3, 3) (planned for a pose tracker; the
    point tracker measures the same poses), None for random ones."""
    encoder = EncoderModel()
    if config.tracker == "points":
        points = PointTrackerModel(config.noise_pos, config.noise_dist)
        m = measure_chain_points(platform, config.poses, config.seed, points, encoder, commanded)
        make_folder(config.recording.parent)
        write_point_campaign(paths, m, platform)
        return m
    tracker = TrackerModel(position_sigma=config.noise_pos, orientation_sigma=config.noise_rot)
    poses = measure(platform, config.poses, config.seed, tracker, encoder, commanded)
    make_folder(config.recording.parent)
    write_campaign_files(paths, poses, platform)
    return poses


def _record(
    config: ChainRunConfig,
    machine: tuple[ChainPlatform, Chains, ChainSet],
    found: calib.Result,
    table: str,
    validated: tuple[Array, tuple[Validation, Validation]],
    theta_errors: dict[str, Array],
    campaign: tuple[Measurements | PointMeasurements, TargetErrors | None, Transform],
    plan: PlannedPoses | None,
) -> None:
    """The run's recording (bench.recording.chain_scene), written atomically: the
    calibration poses on the pose timeline first, then each validation's (`validated`:
    the targets (m, 3) [m] and the validations); the parameter errors (`theta_errors`,
    _theta_errors) as the Recorder's bars, lengths in um, angles in urad, scales in ppm;
    the true machine at each calibration pose, by its FK at the campaign's encoders (n, 6);
    a point tracker's readings and reflectors (`campaign`: the measurements, the target
    errors and the platform's gauge change H; bench.run.chain_points.log_chain_targets);
    the `plan` of planned calibration poses as a UPS run's (bench.run.record.record_plan:
    its poses beside the validation targets, the criterion per exchange pass)."""
    targets, validations = validated
    platform, identified, true = machine
    m, target_errors, H = campaign
    encoders, points = m.encoders, isinstance(m, PointMeasurements)
    ident = found.identification
    recorder = ChainRecorder if plan is None else ChainPlanRecorder
    with recorder(config.recording) as rec:
        rec.log_text("table", table)
        settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(config).items()}
        settings["plan"] = None if config.plan is None else config.plan.source
        rec.log_text("configuration", config_text(settings))
        rec.log_chains({"nominal": platform.nominal, "true": true, "identified": identified})
        at = forward_kinematics(true, encoders).raise_on_failure()
        rec.log_chain_poses(0, true, at.positions, at.rotations, encoders)
        if ident is not None:
            rec.log_iterations(
                [t.residual_rms for t in ident.trace], [t.step_norm for t in ident.trace]
            )
            rec.log_parameter_errors(
                theta_errors["before"], theta_errors["after"], ident.iterations
            )
            rec.log_residuals(0, ident.residuals, points=points)
            if not points:  # the chain residuals of pose data (point data have none)
                rec.log_chain_residuals(true, encoders, ident.residuals)
        if isinstance(m, PointMeasurements) and platform.targets is not None:
            log_chain_targets(rec, platform.targets, ident, target_errors, H, m.points)
        first = config.poses
        for v in validations:
            rec.log_validation(v.name, first, targets, v.before.errors, v.after.errors)
            first += v.before.errors.shape[0]
        if ident is not None and np.all(np.isfinite(ident.covariance)):  # else an exact fit
            radius = float(np.max(np.linalg.norm(identified.platform_joints, axis=1)))
            rec.log_accuracy_map(*chain_workspace_accuracy(
                identified, ident.covariance, ACCURACY_REACH * radius
            ))  # fmt: skip
        if plan is not None and isinstance(rec, ChainPlanRecorder):
            record_plan(rec, plan, platform.nominal.platform_joints, targets)


def _check_outputs(files: dict[str, Path], config: ChainRunConfig) -> None:
    """The output rule (bench.common.outputs) before any work; the recording's folder may
    be missing (made when the run writes)."""
    outputs = [
        Output("--summary" if k == "summary" and config.summary else "--save", path)
        for k, path in files.items()
    ]
    for out in outputs:
        check_name_length(out.path, out.option, TEMPORARY_NAME_EXTRA)
    folder = config.recording.parent
    check_outputs(outputs, (), () if folder.is_dir() else (check_folder(folder, "--save"),))


def _gauge(platform: ChainPlatform) -> tuple[Transform, Transform]:
    """(G, H) taking the true machine's frames into the gauge of the identification
    (calib.estimation.chain_gauge); identities for poses in the base frame, G alone for
    points in the base frame (they fix it, the platform frame is a gauge)."""
    if platform.frames is None and platform.targets is None:
        return Transform.identity(), Transform.identity()
    G, H = chain_gauge_transforms(platform.true, platform.nominal)
    return (Transform.identity() if platform.frames is None else G), H


def _validations(
    platform: ChainPlatform,
    identified: Chains,
    config: ChainRunConfig,
    gauge: tuple[Transform, Transform],
) -> tuple[Array, tuple[Validation, Validation]]:
    """The fresh poses' positions (m, 3) [m] of the true machine and their validations
    (a) FK of the true actuators, (b) the bench. The models' poses are compared with the
    true poses in the gauge frames (`gauge`: G, H), the nominal and the identified alike;
    the bench's targets are those poses, the poses it reaches taken into the gauge."""
    rng = np.random.default_rng([config.seed, _VALIDATION_KEY])
    p_true, R_true = sample_poses(platform.true, config.validation, rng)
    q_true = platform.true.inverse_kinematics(p_true, R_true)
    p, R = poses_in_gauge(p_true, R_true, *gauge)
    fk_errors = []
    for chains in (platform.nominal, identified):
        poses = forward_kinematics(chains, q_true, p, R).raise_on_failure()
        fk_errors.append(pose_error(poses.positions, poses.rotations, p, R))
    fk = Validation(
        "fk",
        "(a) FK of the true actuators through the model",
        PoseErrors(fk_errors[0]),
        PoseErrors(fk_errors[1]),
    )
    session = ChainSession(platform)
    reached = []
    for chains in (platform.nominal, identified):
        settled = session.settle(chains.inverse_kinematics(p, R), keep_states=False)
        reached.append(
            poses_in_gauge(settled.positions, quat_to_matrix(settled.quaternions), *gauge)
        )
    return p, (fk, bench_validation(p, R, reached[0], reached[1]))


def _theta_errors(nominal: Chains, true: ChainSet, identified: Chains) -> dict[str, Array]:
    """theta (model,) minus the true chains' in the identification's gauge, in the
    nominal's chart [m, rad, -]: "before" the nominal's, "after" the identified's."""
    ref = in_chart(true, nominal)
    return {"before": nominal.to_theta() - ref, "after": in_chart(identified, nominal) - ref}


def _parameter_errors(nominal: Chains, errors: dict[str, Array]) -> dict[str, Any]:
    """Max |e| and RMS of `errors` (_theta_errors) before and after, per group, in
    report units."""
    groups = np.array([group_of(n) for n in nominal.parameter_names()])
    out: dict[str, Any] = {}
    for g, (label, unit, factor) in enumerate(GROUPS):
        if not np.any(groups == g):
            continue
        out[label] = {"unit": unit, "count": int(np.sum(groups == g))}
        for when, e in errors.items():
            part = e[groups == g] * factor
            out[label][when] = {
                "max": float(np.max(np.abs(part))), "rms": float(np.sqrt(np.mean(part**2)))
            }  # fmt: skip
    return out


def _parameter_table(params: dict[str, Any]) -> str:
    lines = []
    for label, figures in params.items():
        lines.append(
            f"Parameter error vs hidden truth ({figures['count']} {label}) [{figures['unit']}]"
        )
        lines.append(f"{'':<12}{'max':>12}{'rms':>12}")
        for when in ("before", "after"):
            f = figures[when]
            lines.append(f"{when:<12}{f['max']:>12.3e}{f['rms']:>12.3e}")
        lines.append("")
    return "\n".join(lines)
