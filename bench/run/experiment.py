"""One calibration experiment on the virtual bench (`python -m bench run`).

1. The real platform: nominal design plus hidden errors from a seed (joints, leg offsets
   and scales; thermal growth and backlash, bench.run.terms), the measuring frames
   (`frame="tracker"`) and the reflectors (`tracker="points"`): bench.run.campaign.
2. Calibration: N poses sampled in the workspace (or a plan's: `config.plan`, or
   `config.plan_poses` planned here), commanded through the nominal IK, settled by the
   servos, measured by tracker (target pose or reflector positions) and encoders.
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

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.common.outputs import remove_folders
from bench.common.progress import NullProgress, ProgressLike
from bench.run.campaign import (
    AnyMeasurements,
    Prediction,
    draw_platform,
    identify,
    measure,
    plan_in_run,
    predict,
    write_inputs,
    write_run_plan,
)
from bench.run.config import (
    JOINT_SIGMA_NOTE,
    PLANNED_IN_RUN,
    PlannedPoses,
    RunConfig,
    derive_seeds,
    plan_seed,
)
from bench.run.paths import RunPaths
from bench.run.record import record_run
from bench.run.terms import TermErrors, calibration_drive, read_with_terms
from bench.run.validation import (
    ParameterErrors,
    Validation,
    bench_validation,
    fk_validation,
    format_table,
    parameter_errors,
    parameter_figures,
    plan_figures,
    plan_table,
    validation_figures,
)
from bench.sim.gauge_truth import RegistrationErrors, TargetErrors, TruthInGauge
from bench.sim.real import RealPlatform
from bench.sim.session import Session, Settled, concatenate_settled
from calib.errors import CalibError
from calib.estimation.result import IdentificationResult, write_result
from calib.files.atomic import atomic_write_text
from calib.mechanism.design import default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import metadata_path
from mjcf.options import ModelOptions

Array = NDArray[np.float64]
# Poses are settled in about this many batches so the console shows progress; the
# result does not depend on the batching (each rollout depends on its own command only).
_PROGRESS_BATCHES = 10


@dataclass(frozen=True, eq=False)
class Timings:
    """Wall time of the phases [s]."""

    simulation: float
    identification: float
    validation: float
    logging: float

    @property
    def total(self) -> float:
        """Sum of the phases [s]."""
        return self.simulation + self.identification + self.validation + self.logging


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything one experiment produced.

    Attributes:
        config, seeds: what was run.
        platform: nominal and hidden true design and frames (the bench's truth).
        truth: the truth in the frames the identification reports in.
        calibration: the settled calibration poses (noise-free truth).
        measurements: what the tracker and encoders read at them (poses or points).
        identification: the calib result.
        fk, bench: validations (a) and (b).
        parameters: parameter errors against the truth.
        validation_left_out: validation poses (0-based) left out of both validations,
            where a model's commands leave the stroke.
        registration: identified measuring frames against the truth (tracker frame only).
        targets: a point tracker's nominal and identified reflectors against the truth.
        table: the printed table.
        files: the files written (None: none, library use).
        recording_rows: rows logged per Rerun entity (empty without a recording).
        timings: wall time per phase.
        plan: the planned calibration poses (None: random poses).
        prediction: the planner's figures for them (None without a plan).
    """

    config: RunConfig
    seeds: dict[str, int]
    platform: RealPlatform
    truth: TruthInGauge
    calibration: Settled
    measurements: AnyMeasurements
    identification: IdentificationResult
    fk: Validation
    bench: Validation
    parameters: ParameterErrors
    validation_left_out: tuple[int, ...]
    registration: RegistrationErrors | None
    targets: TargetErrors | None
    table: str
    files: RunPaths | None
    recording_rows: dict[str, int]
    timings: Timings
    plan: PlannedPoses | None = None
    prediction: Prediction | None = None

    def figures(self) -> dict[str, Any]:
        """Every figure of the printed table (report units: mm, rad; ppm, urad)."""
        out: dict[str, Any] = {
            "validation": {
                "fk": validation_figures(self.fk),
                "bench": validation_figures(self.bench),
            },
            "parameters": parameter_figures(self.parameters),
        }
        if self.registration is not None:
            out["registration"] = self.registration.figures()
        if self.targets is not None:
            out["targets"] = self.targets.figures()
        if self.prediction is not None:
            ev = self.prediction.evaluation
            out["plan"] = plan_figures(ev.figures, ev.random, self.parameters, self.fk, self.bench)
        return out

    def summary(self) -> dict[str, Any]:
        """The summary JSON object: configuration, seeds, figures, identification, files."""
        ident = self.identification
        out = {
            "config": self.config.to_dict(),
            "notes": [JOINT_SIGMA_NOTE],
            "seeds": {"master": self.config.seed, **self.seeds},
            "figures": self.figures(),
            "identification": {
                "method": ident.method,
                "model": ident.model,
                "frame": self.config.frame,
                "tracker": self.config.tracker,
                "status": ident.status,
                "iterations": ident.iterations,
                "residual_rms_m": ident.residual_rms,
                "condition_number": ident.condition_number,
            },
            "bench": {
                "settle_steps_max": int(self.calibration.steps.max()),
                "loop_gap_max_m": float(self.calibration.loop_gap.max()),
                "validation_left_out": list(self.validation_left_out),
            },
            "truth": self._truth(),
            "files": {} if self.files is None else self.files.to_dict(),
            "recording_rows": self.recording_rows,
            "timings_s": {**asdict(self.timings), "total": self.timings.total},
        }
        if self.plan is not None and self.prediction is not None:
            out["plan"] = self._plan()
        return out

    def _plan(self) -> dict[str, Any]:
        """Where the poses came from (its settings: under config, or here when planned in
        the run) and what the planner says of them (the figures: `figures()["plan"]`)."""
        assert self.plan is not None and self.prediction is not None
        ev, plan = self.prediction.evaluation, self.plan
        made = {} if self.config.plan is not None else {"settings": plan.settings}
        return {
            "source": plan.source,
            "poses": len(plan),
            **made,
            "trace_iterations": None if plan.trace is None else len(plan.trace.criterion),
            "noise": self.prediction.noise.describe(),
            "notes": list(self.prediction.notes),
            "outside_box": ev.outside_box,
            "infeasible": ev.infeasible,
            "condition_number": ev.observability.condition_number,
            "weakest": [{"direction": w.description, "std": w.std} for w in ev.weakest],
        }

    def _truth(self) -> dict[str, Any]:
        """The hidden leg scales, measuring frames and reflectors (the summary may hold
        the truth; the reflectors in the true platform frame)."""
        out: dict[str, Any] = {"leg_scales": self.platform.true.leg_scales.tolist()}
        if self.platform.frames is not None:
            out["frames"] = self.platform.frames.to_dict()
            if self.config.tracker == "points":
                out["frames"].pop("marker_in_platform")  # none: points, not a target frame
        if self.platform.targets is not None:
            out["targets"] = self.platform.targets.true.tolist()
        return out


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


def _settle(session: Session, commands: Array, progress: ProgressLike, label: str) -> Settled:
    """Settle commands (n, 6) in a few batches, advancing `progress`; one Settled back.

    An error names the phase (`label`) and the pose by its index in `commands`.
    """
    n = commands.shape[0]
    size = max(1, math.ceil(n / _PROGRESS_BATCHES))
    parts: list[Settled] = []
    progress.start(label, n)
    for lo in range(0, n, size):
        try:
            # Nothing reads the MuJoCo states of a run (only fidelity checks do): not kept.
            parts.append(session.settle(commands[lo : lo + size], first=lo, keep_states=False))
        except CalibError as exc:
            raise type(exc)(f"{label}: {exc}") from exc
        progress.advance(parts[-1].commands.shape[0])
    progress.finish()
    return concatenate_settled(parts)


def run_experiment(config: RunConfig, progress: ProgressLike | None = None) -> RunResult:
    """Run one experiment (see the module docstring); prints nothing."""
    prog = NullProgress() if progress is None else progress
    files = config.output_paths()
    if files is not None:  # the output rule: every path checked before any work
        plan_files = () if config.plan is None else (Path(config.plan.source),)
        files.check((*plan_files, *(metadata_path(p) for p in plan_files)))
    seeds = derive_seeds(config.seed)
    t0 = time.perf_counter()
    nominal = default_design()
    platform = draw_platform(config, seeds, nominal)
    session = Session(platform, ModelOptions(gravity=config.gravity))
    plan = config.plan
    if plan is not None or config.plan_poses is not None:
        seeds = {**seeds, "plan": plan_seed(config.seed)}
    if config.plan_poses is not None:
        plan = plan_in_run(config, nominal, platform.targets, seeds["plan"])
    if plan is None:
        cal_p, cal_q = config.workspace.sample(
            nominal, config.poses, np.random.default_rng(seeds["calibration_poses"])
        )
    else:  # commanded exactly as random poses are: through the nominal IK
        cal_p, cal_q = plan.positions, plan.quaternions
    val_p, val_q = config.workspace.sample(
        nominal, config.validation, np.random.default_rng(seeds["validation_poses"])
    )
    val_R = quat_to_matrix(val_q)
    label = "measuring calibration poses" if plan is None else "measuring planned poses"
    hidden, drive = calibration_drive(config, session, session.nominal_commands(cal_p, cal_q))
    try:
        calibration = _settle(session, drive, prog, label)
    except CalibError as exc:
        if plan is None or plan.source == PLANNED_IN_RUN:
            raise
        raise type(exc)(f"{plan.source} (pose k is on line k + 2): {exc}") from exc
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
    commands = np.concatenate(
        [inverse_kinematics(nominal, val_p, val_R), inverse_kinematics(result.design, val_p, val_R)]
    )
    left_out = _outside_stroke(commands, nominal.stroke)
    if left_out:
        keep = np.setdiff1d(np.arange(config.validation), left_out)
        val_p, val_R = val_p[keep], val_R[keep]
        commands = commands[np.concatenate([keep, keep + config.validation])]
    fk = fk_validation(
        platform.true, nominal, result.design, val_p, val_R, truth.poses(val_p, val_R)
    )
    t3 = time.perf_counter()
    m = val_p.shape[0]
    # Each validation pose is commanded twice: through the nominal and the identified model.
    label = f"validating on the bench, {m} poses x 2 models"
    reached = _settle(session, commands, prog, label)
    # The targets are in the frame the model is in; the reached poses are in the true one.
    reached_p, reached_R = truth.poses(reached.positions, quat_to_matrix(reached.quaternions))
    bench = bench_validation(
        val_p, val_R, (reached_p[:m], reached_R[:m]), (reached_p[m:], reached_R[m:])
    )
    params = parameter_errors(truth.design, nominal, result.design, config.calib_model)
    registration = None
    points = config.tracker == "points"
    if truth.frames is not None and result.frames is not None:
        registration = RegistrationErrors.of(result.frames, truth.frames, points)
    targets = None
    if platform.targets is not None and truth.targets is not None and result.targets is not None:
        std = (
            np.full_like(result.targets, np.nan) if result.target_std is None else result.target_std
        )
        targets = TargetErrors.of(platform.targets.nominal, result.targets, truth.targets, std)
    blocks = (registration, targets, TermErrors.of(hidden, result))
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
    t4 = time.perf_counter()

    out = RunResult(
        config, seeds, platform, truth, calibration, measurements, result, fk, bench, params,
        left_out, registration, targets, table, files, {}, Timings(0.0, 0.0, 0.0, 0.0),
        plan, prediction,
    )  # fmt: skip
    rows: dict[str, int] = {}
    if files is None:
        return dataclasses.replace(out, timings=_timings(t0, t1, t2, t3, t4))
    created = files.make_folder()  # only now that the run writes
    try:
        rows = record_run(files.recording, out, reached, val_p)
        write_inputs(files, measurements, nominal, platform.targets)
        write_result(result, files.result)
        if plan is not None and files.plan is not None:
            write_run_plan(files.plan, nominal, plan)
        out = dataclasses.replace(out, recording_rows=rows, timings=_timings(t0, t1, t2, t3, t4))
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
