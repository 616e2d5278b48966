"""The recording of one run (`python -m bench run`): what bench.run.experiment logs into its `.rrd`.

The scene is drawn in the true base frame; the identified geometry, frames and targets,
which live in the gauge frames when the frames or a point tracker's targets are
identified, are moved back into the true ones (bench.sim.gauge_truth). Only
bench.recording imports rerun (DESIGN.md); this module imports bench.recording lazily,
when a recording is written, so a run without one never loads rerun. A run with a plan
records through bench.recording.plan.PlanRecorder: the planned poses, the exchange's
criterion per iteration (or a note that the plan CSV came without one) and the
predicted/achieved table; a PUS or RSS run records its plan by the same record_plan.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from bench.run.config import JOINT_SIGMA_NOTE
from bench.run.planned import PlannedPoses
from calib.mechanism.frames import Frames
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements

if TYPE_CHECKING:
    from bench.recording import Recorder
    from bench.recording.plan import PlanRecorder
    from bench.run.result import RunOutcome
    from bench.sim.session import Settled

Array = NDArray[np.float64]


def record_run(path: Path, run: RunOutcome, reached: Settled, val_p: Array) -> dict[str, int]:
    """Log the experiment into the `.rrd` at `path`; rows logged per entity."""
    from bench.recording import Recorder
    from bench.recording.plan import PlanRecorder
    from bench.recording.recorder import TRACKER_FRAME

    config, platform, truth, result = run.config, run.platform, run.truth, run.identification
    calibration, measurements, params = run.calibration, run.measurements, run.parameters
    n, m = config.poses, val_p.shape[0]
    # One bench clock: the poses are visited one after the other, each settled from home.
    clock = np.cumsum(np.concatenate([calibration.sim_time, reached.sim_time[m:]]))
    # Readings are children of the frame they were taken in: the true tracker's, or the world.
    seen_in = "world" if platform.frames is None else f"{TRACKER_FRAME}/true"
    recorder: type[Recorder] = Recorder if run.plan is None else PlanRecorder
    with recorder(path) as rec:
        rec.log_text(
            "config",
            f"configuration ({JOINT_SIGMA_NOTE})\n" + json.dumps(config.to_dict(), indent=2),
        )
        identified = truth.design_in_true_frames(result.design)
        rec.log_designs(
            {"nominal": platform.nominal, "true": platform.true, "identified": identified}
        )
        _record_payload(rec, run)
        if platform.frames is not None:
            _record_frames(rec, run, platform.frames)
        R = quat_to_matrix(calibration.quaternions)
        if isinstance(measurements, Measurements):
            measured = "world/tracker" if platform.frames is None else f"{seen_in}/measured"
            rec.log_poses(
                0, platform.true, calibration.positions, R, clock[:n],
                measurements.positions, measurements.rotations, measured_entity=measured,
            )  # fmt: skip
            rec.log_measured_cloud(measurements.positions, entity=f"{measured}_all")
        else:
            rec.log_poses(0, platform.true, calibration.positions, R, clock[:n])
            _record_points(rec, run, measurements, clock[:n], f"{seen_in}/points")
        rec.log_iterations(
            [r.residual_rms for r in result.trace], [r.step_norm for r in result.trace]
        )
        rec.log_parameter_errors(params.before, params.after, result.iterations)
        rec.log_residuals(0, result.residuals, points=isinstance(measurements, PointMeasurements))
        if run.terms is not None and isinstance(measurements, Measurements):
            _record_terms(rec, run, measurements)
        rec.log_poses(
            n,
            platform.true,
            reached.positions[m:],
            quat_to_matrix(reached.quaternions[m:]),
            clock[n:],
            label="validation ",
        )
        rec.log_validation("fk", n, val_p, run.fk.before.errors, run.fk.after.errors)
        rec.log_validation("bench", n, val_p, run.bench.before.errors, run.bench.after.errors)
        if np.all(np.isfinite(result.covariance)):  # unknown std (an exact fit): no map
            from bench.recording.accuracy import workspace_accuracy

            rec.log_accuracy_map(*workspace_accuracy(
                result.design, result.covariance, config.calib_model, config.workspace.translation
            ))  # fmt: skip
        rec.log_text("table", run.table)
        if run.plan is not None and isinstance(rec, PlanRecorder):  # PlanRecorder with a plan
            record_plan(rec, run.plan, run.platform.nominal.platform_joints, val_p)
        info = rec.close()
    return info.rows


def _record_payload(rec: Recorder, run: RunOutcome) -> None:
    """The payload on the platform, as the steel sphere its inertia is simulated as
    (mjcf.servo), at its centre of mass; nothing without a payload."""
    from mjcf.servo import payload_sphere_radius

    load = run.config.term_settings.load
    if load is None:
        return
    levels = ", ".join(f"{v:g}" for v in run.config.payload_levels)
    label = f"payload {load.mass:g} kg (levels {levels}) at its centre of mass"
    rec.log_payload(load.com, payload_sphere_radius(load.mass), label)


def _record_terms(rec: Recorder, run: RunOutcome, m: Measurements) -> None:
    """The residuals against the terms' covariates before (the nominal, no term) and after,
    and the coefficients hidden and identified (bench.recording.terms)."""
    from bench.recording.terms import TermView, log_terms
    from calib.estimation.problem import base_poses
    from calib.mechanism.terms import leg_forces

    if run.terms is None or m.covariates is None:
        return
    result, cov, nominal = run.identification, m.covariates, run.platform.nominal
    p, R = base_poses(m, result.frames)
    Ra = np.einsum("nij,kj->nki", R, nominal.platform_joints)
    lengths = np.linalg.norm(Ra - nominal.base_joints[None] + p[:, None, :], axis=2)
    before = nominal.leg_offsets + nominal.leg_scales * m.encoders - lengths
    load = run.config.term_settings.load
    views = []
    for term, hidden, found in run.terms.rows:
        x = {"thermal": cov.temperature, "backlash": cov.direction}.get(term)
        if term == "compliance" and cov.mass is not None and load is not None:
            x = leg_forces(result.design, p, R, cov.mass, load)
        if x is not None:
            views.append(TermView(term, x, hidden, found))
    log_terms(rec, views, before, np.asarray(result.residuals, dtype=float))


def record_plan(rec: PlanRecorder, plan: PlannedPoses, joints: Array, val_p: Array) -> None:
    """The planned poses beside the random validation targets (`joints` (6, 3): the nominal
    platform joints [m]), the exchange's criterion per iteration when known, and a text
    saying where the plan came from; UPS and chain runs alike."""
    R = quat_to_matrix(plan.quaternions)
    rec.log_planned_poses(plan.positions, R, joints, val_p)
    lines = [f"plan: {len(plan)} calibration poses, {plan.source}"]
    if plan.trace is None:
        lines.append(
            "no exchange trace: the run has only the plan CSV (no sidecar with a trace), so "
            "the criterion per exchange iteration is not recorded"
        )
    else:
        t = plan.trace
        rec.log_plan_trace(t.kind, t.restart, t.iteration, t.criterion, t.exchanges)
        origin = "the plan's sidecar" if t.exchanges is None else "the planner in this run"
        lines.append(
            f"exchange trace from {origin}: {t.criterion.size} iterations over "
            f"{np.unique(t.restart).size} starts, {t.kind.upper()}-criterion in um"
        )
    lines.append(f"settings: {json.dumps(plan.settings)}")
    rec.log_text("plan", "\n".join(lines))


def _record_frames(rec: Recorder, run: RunOutcome, true_frames: Frames) -> None:
    """The tracker and (pose tracker) target frames, true and identified, in the true
    frames; the registration errors."""
    truth = run.truth
    stand = true_frames.base_in_tracker.inverse()
    stands = {"true": (stand.position, stand.rotation)}
    markers = {"true": (true_frames.marker_in_platform.position,
                        true_frames.marker_in_platform.rotation)}  # fmt: skip
    found = run.identification.frames
    if found is not None:
        # Identified frames are in the gauge: x_gauge = G x_true, so T_bt = G^-1 T_bt,gauge.
        s = truth.G.inverse().compose(found.base_in_tracker.inverse())
        k = truth.H.inverse().compose(found.marker_in_platform)
        stands["identified"] = (s.position, s.rotation)
        markers["identified"] = (k.position, k.rotation)
    # A point tracker measures no target frame: its reflectors are drawn instead.
    rec.log_tracker_frames(stands, {} if run.config.tracker == "points" else markers)
    if run.registration is not None:
        rec.log_registration(list(run.registration.rows()), run.identification.iterations)
        rec.log_text("registration", run.registration.table())


def _record_points(
    rec: Recorder, run: RunOutcome, measurements: PointMeasurements, clock: Array, entity: str
) -> None:
    """The measured points per pose and as a cloud; the reflectors nominal, true and
    identified on the platform (identified ones moved back from the gauge: c = H^-1 c_g)."""
    rec.log_point_readings(0, measurements.points, clock, entity)
    targets = run.platform.targets
    if targets is None:
        return
    shown: dict[str, Array] = {"nominal": targets.nominal, "true": targets.true}
    if run.identification.targets is not None:
        shown["identified"] = run.truth.H.inverse().apply(run.identification.targets)
    rec.log_targets(shown)
    if run.targets is not None:
        rec.log_target_errors(run.targets.rows(), run.identification.iterations)
        rec.log_text("targets", run.targets.table())
