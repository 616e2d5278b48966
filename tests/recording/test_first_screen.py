"""What a new user meets first in a tracker-frame run, a planned run and a sweep:
one readable tracker label, the tracker's line of sight, the validation chart saying in
which frame its errors are, the plan in its own tabs with its labels on hover, a sweep
layout without a time panel, configurations with readable numbers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.recording import Recorder, record_sweep
from bench.recording.common import config_text, tidy_numbers
from bench.recording.plan import PlanRecorder
from bench.recording.readback import layout_problems, read_layout, shown_entities, time_panel
from bench.recording.tracker import TRACKER_FRAME
from calib.mechanism.design import default_design
from calib.mechanism.rotations import rpy_to_matrix
from tests.rrd_read import rrd_column

PANEL_HIDDEN = "1"  # rerun.blueprint.components.PanelState.Hidden


def _run(rec: Recorder, rng: np.random.Generator, n: int = 12, m: int = 5) -> NDArray[np.float64]:
    """A run's content in the tracker's own frame, from synthetic data; the readings."""
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 3e-3, 36))
    rec.log_text("config", json.dumps({"noise_pos": 9.999999999999999e-06}, indent=2))
    rec.log_designs({"nominal": nominal, "true": true, "identified": true})
    stand = (np.array([1.5, -1.0, 0.8]), rpy_to_matrix(np.array([0.1, -0.2, 2.5])))
    marker = (np.array([0.0, 0.0, 0.05]), np.eye(3))
    rec.log_tracker_frames({"true": stand, "identified": stand},
                           {"true": marker, "identified": marker})  # fmt: skip
    p = np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.03, 0.03, (n + m, 3))
    R = rpy_to_matrix(rng.uniform(-0.05, 0.05, (n + m, 3)))
    readings: NDArray[np.float64] = rng.normal(0.0, 1.0, (n, 3)) + np.array([-1.5, 1.0, 0.0])
    measured = f"{TRACKER_FRAME}/true/measured"
    rec.log_poses(0, true, p[:n], R[:n], np.arange(n) * 0.1, readings, R[:n],
                  measured_entity=measured)  # fmt: skip
    rec.log_measured_cloud(readings, entity=f"{measured}_all")
    rec.log_iterations([1e-3, 2e-5], [2e-3, 1e-9])
    rec.log_residuals(0, rng.normal(0, 1e-6, (n, 6)))
    rec.log_poses(n, true, p[n:], R[n:], label="validation ")
    errors = rng.normal(0, 1e-4, (m, 6))
    rec.log_validation("fk", n, p[n:], errors * 10, errors)
    rec.log_text("table", "the table")
    return readings


def test_a_tracker_frame_run_shows_one_tracker_label_and_its_line_of_sight(
    tmp_path: Path,
) -> None:
    path = tmp_path / "tracker.rrd"
    with Recorder(path) as rec:
        readings = _run(rec, np.random.default_rng(1))
        rec.close()
    assert layout_problems(path) == []
    # The identified triad sits on the true one: only the true tracker's label is drawn.
    names = ("true", "identified")
    labels = {n: rrd_column(path, f"/{TRACKER_FRAME}/{n}", "Points3D:labels") for n in names}
    assert labels == {"true": [["tracker (true)"]], "identified": [["tracker (identified)"]]}
    shown = {n: rrd_column(path, f"/{TRACKER_FRAME}/{n}", "Points3D:show_labels") for n in labels}
    assert shown == {"true": [[True]], "identified": [[False]]}
    assert rrd_column(path, "/world/platform/marker/true", "Points3D:show_labels") == [[False]]
    # The line of sight runs from the tracker to the middle of what it measured, static.
    sight = f"/{TRACKER_FRAME}/true/line_of_sight"
    ((strip,),) = rrd_column(path, sight, "LineStrips3D:strips")
    assert np.allclose(strip, [[0.0, 0.0, 0.0], readings.mean(axis=0)], atol=1e-6)
    views, _ = read_layout(path)
    scene = next(v for v in views if v.name.startswith("bench [m]"))
    assert sight in shown_entities(path)[scene.name]
    # The validation chart says in which frame its errors are absolute.
    text = rrd_column(path, "/charts/validation/text", "Points2D:labels")[0]
    assert "in the identified base frame (known to the joints' std)" in text
    # The configuration reads 1e-05, not the float's round-off.
    (config,) = rrd_column(path, "/log/config", "TextDocument:text")
    assert '"noise_pos": 1e-05' in config[0] and "9.99999" not in config[0]


def test_a_base_frame_run_has_no_line_of_sight_and_no_frame_caption(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    design = default_design()
    p = np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.03, 0.03, (6, 3))
    R = rpy_to_matrix(rng.uniform(-0.05, 0.05, (6, 3)))
    path = tmp_path / "base.rrd"
    with Recorder(path) as rec:
        rec.log_designs({"nominal": design, "true": design})
        rec.log_poses(0, design, p, R, None, p, R)
        rec.log_measured_cloud(p)
        rec.log_validation("fk", 0, p, np.full((6, 6), 1e-3), np.full((6, 6), 1e-6))
        rows = rec.close().rows
    assert not any(e.endswith("line_of_sight") for e in rows)
    text = rrd_column(path, "/charts/validation/text", "Points2D:labels")[0]
    assert not any("base frame" in t for t in text)


def test_a_planned_run_shows_the_plan_in_its_own_tabs(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    design = default_design()
    path = tmp_path / "plan.rrd"
    k, starts = 9, 3
    with PlanRecorder(path) as rec:
        _run(rec, rng)
        planned = np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.05, 0.05, (k, 3))
        R = rpy_to_matrix(rng.uniform(-0.1, 0.1, (k, 3)))
        rec.log_planned_poses(planned, R, design.platform_joints, planned[:4] + 0.01)
        restart = np.repeat(np.arange(starts), 4)
        iteration = np.tile(np.arange(4), starts)
        criterion = 1e-5 * (1.0 + 1.0 / (1.0 + iteration)) * (1.0 + 0.1 * restart)
        rec.log_plan_trace("d", restart, iteration, criterion)
        rec.close()
    assert layout_problems(path) == []
    views, _ = read_layout(path)
    names = {v.name: v for v in views}
    plan = names["plan [m]: 9 planned poses (magenta), 4 random validation (cyan)"]
    shown = shown_entities(path)
    assert "/world/plan/planned/origins" in shown[plan.name]
    # Not over the bench's platform.
    scene = next(v for v in views if v.name.startswith("bench [m]"))
    assert not any(e.startswith("/world/plan/") for e in shown[scene.name])
    for entity in ("/world/plan/planned/origins", "/world/plan/random_validation"):
        assert rrd_column(path, entity, "Points3D:show_labels") == [[False]], entity
    # The criterion per pass, one line per start, in um on a log axis.
    assert "planner: D-criterion [µm, log] per pass" in names
    text = rrd_column(path, "/charts/plan_criterion/text", "Points2D:labels")[0]
    assert {"start 0", "start 2", "3 starts of the exchange, one line each"} <= set(text)
    assert "plan [m, rad]" not in names  # no /log/plan text was logged here


def test_the_sweep_layout_needs_no_time_panel_and_its_configuration_reads_at_a_glance(
    tmp_path: Path,
) -> None:
    class Config:
        trials = 5

        def digest(self) -> str:
            return "1" * 64

        def to_dict(self) -> dict[str, Any]:
            return {"sigma_positions": list(np.logspace(-6, -4, 5)), "poses": [30, 60]}

    rows = [
        {"n_poses": n, "sigma_position": s, "estimator": "gls", "trials": 5, "rmse": 2 * s,
         "bound_std": 2 * s, "ratio": 1.0, "z_rms": 1.0, "val_position_rms": s}
        for n in (30, 60) for s in np.logspace(-6, -4, 5)
    ]  # fmt: skip
    path = tmp_path / "sweep.rrd"
    record_sweep(path, Config(), rows)
    assert layout_problems(path) == []
    assert time_panel(path)["state"] == PANEL_HIDDEN
    (config,) = rrd_column(path, "/log/sweep_config", "TextLog:text")
    assert json.loads(config[0]) == json.loads(config_text(Config().to_dict()))
    assert '"sigma_positions": [1e-06, 3.16228e-06, 1e-05, 3.16228e-05, 0.0001]' in config[0]
    assert '"poses": [30, 60]' in config[0]


def test_tidy_numbers_shortens_round_off_only() -> None:
    text = "9.999999999999999e-06, 0.30000000000000004, 1.805e+00, 0.001234, 12, a1.2345678b"
    assert tidy_numbers(text) == "1e-05, 0.3, 1.805e+00, 0.001234, 12, a1.2345678b"
    assert tidy_numbers("-3.1622776601683795e-05 v1.2.3456789") == "-3.16228e-05 v1.2.3456789"
