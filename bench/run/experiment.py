"""One calibration experiment on the virtual bench (`python -m bench run`).

1. The real platform: the nominal design plus hidden errors drawn from a seed (joint
   centres, leg offsets, leg scales) and, with `frame="tracker"`, the hidden measuring
   frames (where the tracker stands, where its target sits on the platform); with
   `tracker="points"` the hidden reflector positions (bench.run.campaign).
2. Calibration: N poses sampled in the workspace (or a plan's poses: `config.plan`, or
   `config.plan_poses` planned here), commanded through the nominal inverse
   kinematics, settled by the simulated servos, measured by tracker and encoders (a pose
   tracker: the target frame's pose; a point tracker: the reflectors' positions).
3. Identification through the same code as `python -m calib identify` (calib.estimation.procedure,
   calib.estimation.point_procedure for points), from the measurements alone.
4. Validation on M fresh poses: (a) the paper's FK comparison, (b) on the bench, targets
   commanded through the nominal and the identified inverse kinematics, the platform
   settles, and the error of the (noise-free, true) pose it reaches is taken. In the
   tracker's frame (and for a point tracker's platform frame) the identified model lives
   in the gauge frames (bench.sim.gauge_truth): true poses are expressed in them before they
   are compared, parameters and targets are compared with the truth in the gauge, and the
   identified frames with the true ones. With a plan, the planner's predicted figures
   for the poses commanded (bench.run.campaign.predict) are set beside the achieved ones.
5. Outputs, all written after everything succeeded, each atomically: the measurement CSV
   (+ metadata), the nominal geometry (with the nominal `targets` of a point tracker) and
   the result JSON beside the recording (so that `python -m calib identify --nominal
   <stem>.nominal.json --measurements <stem>.csv` reproduces the identification), the
   `.rrd` recording (bench.run.record) and the summary JSON; with `plan_poses`, the plan
   made (`<stem>.plan.csv` and its sidecar, which `--plan` commands again).

Seeds (bench.run.config): the master seed is expanded into one child seed per random
stream; all are recorded in the summary. The measurement metadata mirrors a real
machine's data: it keeps the sensor configuration and the calibration-pose and noise
seeds, never the master or hidden-error seed nor the error model, from which the truth
could be rebuilt.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bench.common.outputs import remove_folders
from bench.common.progress import NullProgress, ProgressLike
from bench.run.campaign import (
    Prediction,
    draw_platform,
    identify,
    measure,
    plan_in_run,
    predict,
    write_inputs,
    write_run_plan,
)
from bench.run.config import RunConfig, derive_seeds, plan_seed
from bench.run.paths import RunPaths
from bench.run.planned import PLANNED_IN_RUN, PlannedPoses
from bench.run.record import record_run
from bench.run.result import RunOutcome, RunResult, Timings
from bench.run.terms import (
    TermErrors,
    calibration_drive,
    compensated,
    read_with_terms,
    run_options,
    term_errors,
)
from bench.run.validation import (
    ParameterErrors,
    Validation,
    bench_validation,
    fk_validation,
    format_table,
    parameter_errors,
    plan_table,
)
from bench.sim.gauge_truth import RegistrationErrors, TargetErrors, TruthInGauge
from bench.sim.real import RealPlatform
from bench.sim.session import Session, Settled, concatenate_settled
from bench.sim.terms import TermCampaign
from calib.errors import CalibError
from calib.estimation.result import IdentificationResult, write_result
from calib.files.atomic import atomic_write_text
from calib.mechanism.design import Design, default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import metadata_path

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
# Poses are settled in about this many batches so the console shows progress; the
# result does not depend on the batching (each rollout depends on its own command only).
_PROGRESS_BATCHES = 10


def _outside_stroke(commands: Array, stroke: tuple[float, float] | None) -> tuple[int, ...]:
    """Validation poses (0-based) whose nominal or identified command leaves the stroke.

    `commands` (2m, 6) [m]: the nominal then the identified commands of m poses. The poses
    are sampled with the nominal commands inside the stroke; the identified ones can step
    out by the size of the hidden errors, and no machine can be commanded there.
    """
    if stroke is None:
        return ()
    m = commands.shape[0] // 2
    out = np.any((commands < stroke[0]) | (commands > stroke[1]), axis=1)
    return tuple(int(j) for j in np.flatnonzero(out[:m] | out[m:]))


def _settle(
    session: Session,
    commands: Array,
    progress: ProgressLike,
    label: str,
    levels: IntArray | None = None,
) -> Settled:
    """Settle commands (n, 6) in a few batches, advancing `progress`; one Settled back.

    An error names the phase (`label`) and the pose by its index in `commands`; `levels`
    (n,) each pose's payload (bench.run.terms), None without one.
    """
    n = commands.shape[0]
    size = max(1, math.ceil(n / _PROGRESS_BATCHES))
    parts: list[Settled] = []
    progress.start(label, n)
    for lo in range(0, n, size):
        try:
            # Nothing reads the MuJoCo states of a run (only fidelity checks do): not kept.
            rows = slice(lo, lo + size)
            level = None if levels is None else levels[rows]
            parts.append(session.settle(commands[rows], first=lo, keep_states=False, levels=level))
        except CalibError as exc:
            raise type(exc)(f"{label}: {exc}") from exc
        progress.advance(parts[-1].commands.shape[0])
    progress.finish()
    return concatenate_settled(parts)


def run_experiment(config: RunConfig, progress: ProgressLike | None = None) -> RunResult:
    """Run one experiment (see the module docstring); prints nothing."""
    prog = NullProgress() if progress is None else progress
    files = _checked_outputs(config)
    seeds = derive_seeds(config.seed)
    if config.pose_seed is not None:  # the same machine measured on other poses
        seeds["calibration_poses"] = derive_seeds(config.pose_seed)["calibration_poses"]
    t0 = time.perf_counter()
    nominal = default_design()
    platform = draw_platform(config, seeds, nominal)
    session = Session(platform, run_options(config, platform.true), payloads=config.loading.masses)
    plan, seeds = _calibration_plan(config, nominal, platform, seeds)
    val_p, val_q = config.workspace.sample(
        nominal, config.validation, np.random.default_rng(seeds["validation_poses"])
    )
    hidden, calibration = _settle_calibration(session, config, nominal, plan, seeds, prog)
    measurements = read_with_terms(hidden, measure(session, calibration, config, seeds))
    t1 = time.perf_counter()
    result = identify(nominal, measurements, config, platform.targets)
    prediction = None
    if plan is not None:
        prediction = predict(
            config, nominal, plan, measurements, result, platform.targets, seeds["plan"]
        )
    t2 = time.perf_counter()
    true_targets = None if platform.targets is None else platform.targets.true
    truth = TruthInGauge.of(platform.true, nominal, platform.frames, true_targets)
    val_p, val_R, commands, left_out = _validation_poses(
        config, nominal, result, val_p, quat_to_matrix(val_q)
    )
    m = val_p.shape[0]
    commands[m:] = compensated(config, result, commands[m:], val_p, val_R)
    fk = fk_validation(
        platform.true, nominal, result.design, val_p, val_R, truth.poses(val_p, val_R)
    )
    t3 = time.perf_counter()
    bench, reached = _bench_validation(session, config, commands, truth, (val_p, val_R), prog)
    params = parameter_errors(truth.design, nominal, result.design, config.calib_model)
    registration, targets = _identified_extras(config, platform, truth, result)
    blocks = (registration, targets, term_errors(config, platform, hidden, calibration, result))
    outcome = RunOutcome(
        config=config,
        seeds=seeds,
        platform=platform,
        truth=truth,
        calibration=calibration,
        measurements=measurements,
        identification=result,
        fk=fk,
        bench=bench,
        parameters=params,
        validation_left_out=left_out,
        registration=registration,
        targets=targets,
        table=_table(config, fk, bench, params, left_out, blocks, plan, prediction),
        plan=plan,
        prediction=prediction,
        terms=blocks[2],
    )
    t4 = time.perf_counter()
    if files is None:
        return RunResult.of(
            outcome, files=None, recording_rows={}, timings=_timings(t0, t1, t2, t3, t4)
        )
    return _write_outputs(files, outcome, nominal, reached, val_p, (t0, t1, t2, t3, t4))


def _checked_outputs(config: RunConfig) -> RunPaths | None:
    """The run's output paths, every one checked before any work (the output rule)."""
    files = config.output_paths()
    if files is not None:
        plan_files = () if config.plan is None else (Path(config.plan.source),)
        files.check((*plan_files, *(metadata_path(p) for p in plan_files)))
    return files


def _calibration_plan(
    config: RunConfig, nominal: Design, platform: RealPlatform, seeds: dict[str, int]
) -> tuple[PlannedPoses | None, dict[str, int]]:
    """The calibration poses' plan (the configuration's, one planned here, or None for
    random poses) and the seeds, with the plan's seed when there is a plan."""
    plan = config.plan
    if plan is not None or config.plan_poses is not None:
        seeds = {**seeds, "plan": plan_seed(config.seed)}
    if config.plan_poses is not None:
        plan = plan_in_run(config, config.plan_poses, nominal, platform.targets, seeds["plan"])
    return plan, seeds


def _settle_calibration(
    session: Session,
    config: RunConfig,
    nominal: Design,
    plan: PlannedPoses | None,
    seeds: dict[str, int],
    progress: ProgressLike,
) -> tuple[TermCampaign | None, Settled]:
    """The calibration poses (random, or the plan's) commanded exactly as random poses
    are, through the nominal IK, the slides driven by the hidden non-geometric terms
    (bench.run.terms; None without any), and settled; an error in a plan file's pose
    names it."""
    if plan is None:
        cal_p, cal_q = config.workspace.sample(
            nominal, config.poses, np.random.default_rng(seeds["calibration_poses"])
        )
    else:
        cal_p, cal_q = plan.positions, plan.quaternions
    label = "measuring calibration poses" if plan is None else "measuring planned poses"
    hidden, drive = calibration_drive(config, session, session.nominal_commands(cal_p, cal_q))
    try:
        levels = config.loading.pose_levels(drive.shape[0])
        return hidden, _settle(session, drive, progress, label, levels)
    except CalibError as exc:
        if plan is None or plan.source == PLANNED_IN_RUN:
            raise
        raise type(exc)(f"{plan.source} (pose k is on line k + 2): {exc}") from exc


def _validation_poses(
    config: RunConfig, nominal: Design, result: IdentificationResult, val_p: Array, val_R: Array
) -> tuple[Array, Array, Array, tuple[int, ...]]:
    """The validation poses kept (m, 3), (m, 3, 3), their commands (2m, 6) [m] (nominal,
    then identified) and the poses left out (0-based) where a command leaves the stroke."""
    commands = np.concatenate(
        [inverse_kinematics(nominal, val_p, val_R), inverse_kinematics(result.design, val_p, val_R)]
    )
    left_out = _outside_stroke(commands, nominal.stroke)
    if left_out:
        keep = np.setdiff1d(np.arange(config.validation), left_out)
        val_p, val_R = val_p[keep], val_R[keep]
        commands = commands[np.concatenate([keep, keep + config.validation])]
    return val_p, val_R, commands, left_out


def _bench_validation(
    session: Session,
    config: RunConfig,
    commands: Array,
    truth: TruthInGauge,
    poses: tuple[Array, Array],
    progress: ProgressLike,
) -> tuple[Validation, Settled]:
    """Validation (b): each pose (m, 3), (m, 3, 3) commanded twice, through the nominal and
    the identified model (with a payload, the same payload level twice), settled; the
    errors of the poses reached, and the settled poses."""
    val_p, val_R = poses
    m = val_p.shape[0]
    label = f"validating on the bench, {m} poses x 2 models"
    level = config.loading.pose_levels(m)
    levels = None if level is None else np.concatenate([level, level])
    reached = _settle(session, commands, progress, label, levels)
    if levels is not None:
        # Under load the P-D servos droop by f_i / kp; a real controller's integral action
        # drives the encoder onto the command (one correction: the droop hardly changes).
        droop = commands - reached.encoders
        reached = _settle(session, commands + droop, progress, label + ", droop corrected", levels)
    # The targets are in the frame the model is in; the reached poses are in the true one.
    reached_p, reached_R = truth.poses(reached.positions, quat_to_matrix(reached.quaternions))
    bench = bench_validation(
        val_p, val_R, (reached_p[:m], reached_R[:m]), (reached_p[m:], reached_R[m:])
    )
    return bench, reached


def _identified_extras(
    config: RunConfig, platform: RealPlatform, truth: TruthInGauge, result: IdentificationResult
) -> tuple[RegistrationErrors | None, TargetErrors | None]:
    """The identified measuring frames and a point tracker's reflectors against the truth
    (None where the run identifies none)."""
    registration = None
    if truth.frames is not None and result.frames is not None:
        registration = RegistrationErrors.of(
            result.frames, truth.frames, config.tracker == "points"
        )
    targets = None
    if platform.targets is not None and truth.targets is not None and result.targets is not None:
        std = (
            np.full_like(result.targets, np.nan) if result.target_std is None else result.target_std
        )
        targets = TargetErrors.of(platform.targets.nominal, result.targets, truth.targets, std)
    return registration, targets


def _table(
    config: RunConfig,
    fk: Validation,
    bench: Validation,
    params: ParameterErrors,
    left_out: tuple[int, ...],
    blocks: tuple[RegistrationErrors | None, TargetErrors | None, TermErrors | None],
    plan: PlannedPoses | None,
    prediction: Prediction | None,
) -> str:
    """The printed table: validations, parameters, frames, reflectors and non-geometric
    terms (`blocks`, each None when absent), plan, left-out poses."""
    extra = "\n".join(b.table() for b in blocks if b is not None)
    if plan is not None and prediction is not None:
        ev = prediction.evaluation
        extra += ("\n" if extra else "") + plan_table(
            ev.figures, ev.random, params, fk, bench, prediction.lines(plan)
        )
    table = format_table((fk, bench), params, extra)
    if left_out:
        poses = ", ".join(str(j) for j in left_out)
        table += (
            f"\nvalidation poses {poses} (of 0..{config.validation - 1}) left out: a model's"
            " commands there leave the stroke\n"
        )
    return table


def _write_outputs(
    files: RunPaths,
    outcome: RunOutcome,
    nominal: Design,
    reached: Settled,
    val_p: Array,
    clock: tuple[float, float, float, float, float],
) -> RunResult:
    """Write the recording, the inputs, the result, a plan made here and the summary (each
    atomically; the folder made only now, and removed again if a first write fails)."""
    created = files.make_folder()
    try:
        rows = record_run(files.recording, outcome, reached, val_p)
        write_inputs(
            files, outcome.measurements, nominal, outcome.platform.targets,
            outcome.config.term_settings,
        )  # fmt: skip
        write_result(outcome.identification, files.result)
        if outcome.plan is not None and files.plan is not None:
            write_run_plan(files.plan, nominal, outcome.plan)
        out = RunResult.of(outcome, files=files, recording_rows=rows, timings=_timings(*clock))
        atomic_write_text(files.summary, json.dumps(out.summary(), indent=2) + "\n")
    except BaseException:
        remove_folders(created)  # those still empty: a failed first write leaves none
        raise
    return out


def _timings(t0: float, t1: float, t2: float, t3: float, t4: float) -> Timings:
    """The phases' wall times; logging runs from t4 to now."""
    return Timings(
        simulation=(t1 - t0) + (t4 - t3),
        identification=t2 - t1,
        validation=t3 - t2,
        logging=time.perf_counter() - t4,
    )
