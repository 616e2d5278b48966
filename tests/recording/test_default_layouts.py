"""The recordings' default layouts, read back from the `.rrd` as a person would meet them:
every view's entities exist and show data on the time panel's timeline at the default
cursor (the end of it), titles carry units and the arrows' factors, the charts' and the
accuracy map's figures are the ones logged."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from bench.recording import POSE_TIMELINE, SWEEP_TIMELINE, Recorder, record_sweep
from bench.recording.accuracy import predicted_pose_std, workspace_accuracy, workspace_grid
from bench.recording.chart import Axis, Chart
from bench.recording.readback import (
    default_cursor,
    layout_problems,
    read_layout,
    shown_entities,
)
from bench.recording.recorder import TRACKER_FRAME
from bench.recording.stream import RecordingFile
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from calib.mechanism.design import default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rpy_to_matrix
from tests.rrd_read import rrd_column

TIMES = "\u00d7"  # the multiplication sign of the titles' factors
UNITS = ("[m]", "[mm", "[µm", "[µrad", "[rad", "[-]", "[m,")


def _scene(rec: Recorder, n: int, m: int, seed: int = 0) -> dict[str, Any]:
    """Everything a run logs, from synthetic data; returns what a test compares with."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 3e-3, 36))
    identified = true.with_theta(true.to_theta(36) + rng.normal(0.0, 1e-4, 36))
    rec.log_text("config", "seed 0")
    hidden = rec.log_designs({"nominal": nominal, "true": true, "identified": identified})
    p = np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.03, 0.03, (n + m, 3))
    R = rpy_to_matrix(rng.uniform(-0.05, 0.05, (n + m, 3)))
    rec.log_poses(0, true, p[:n], R[:n], np.arange(n) * 0.1, p[:n] + 1e-5, R[:n])
    rec.log_measured_cloud(p[:n])
    rec.log_iterations([1e-3, 2e-5, 1e-5], [2e-3, 1e-6, 1e-14])
    rec.log_parameter_errors(rng.normal(0, 3e-3, 36), rng.normal(0, 1e-4, 36), 3)
    q = inverse_kinematics(true, p[:n], R[:n])
    # Residuals with a slope on leg 2: what a 1 % scale error leaves behind.
    residuals = rng.normal(0, 1e-6, (n, 6))
    residuals[:, 1] += 0.01 * (q[:, 1] - q[:, 1].mean())
    rec.log_residuals(0, residuals)
    rec.log_poses(n, true, p[n:], R[n:], label="validation ")
    errors = {w: rng.normal(0, s, (m, 6)) for w, s in (("before", 1e-3), ("after", 5e-6))}
    for name in ("fk", "bench"):
        rec.log_validation(name, n, p[n:], errors["before"], errors["after"])
    rec.log_text("table", "the table")
    return {"hidden": hidden, "q": q, "residuals": residuals, "errors": errors}


@pytest.fixture(scope="module")
def run_rrd(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    path = tmp_path_factory.mktemp("layout") / "run.rrd"
    with Recorder(path) as rec:
        logged = _scene(rec, 30, 8)
        design = default_design()
        cov = np.diag(np.full(36, (20e-6) ** 2))
        logged["map"] = workspace_accuracy(design, cov, 36, 0.05, per_axis=5)
        rec.log_accuracy_map(*logged["map"])
        rec.close()
    return path, logged


def test_every_view_of_the_run_shows_data_at_the_default_cursor(
    run_rrd: tuple[Path, dict[str, Any]],
) -> None:
    path, _ = run_rrd
    assert layout_problems(path) == []
    views, timeline = read_layout(path)
    assert timeline == POSE_TIMELINE
    assert default_cursor(path, POSE_TIMELINE) == 30 + 8 - 1
    kinds = {v.kind for v in views}
    assert {"3D", "2D", "TimeSeries", "BarChart", "TextDocument"} <= kinds
    # No view of the first screen plots the iteration timeline's series: they would be
    # empty on the pose timeline (they stay in the recording, see below).
    assert not any(v.origin.startswith("/identify") for v in views)
    for view in views:
        assert any(u in view.name for u in UNITS), view.name
    names = {v.name for v in views}
    scene = next(n for n in names if n.startswith("bench [m]"))
    # The arrows' exaggerations, as logged, are in the 3D view's title.
    assert f"{TIMES}{run_rrd[1]['hidden']:g} nominal→true" in scene
    (labels,) = rrd_column(path, "/world/base/joint_errors_remaining", "Arrows3D:labels")
    remaining = float(labels[0].rsplit("x", 1)[1])
    assert f"{TIMES}{remaining:g} true→identified" in scene
    assert {"before/after calibration [mm, rad]", "configuration [m, rad]"} <= names
    assert f"predicted position std [µm] over {len(run_rrd[1]['map'][0])} poses" in names
    assert any(n.startswith("leg residual [µm] vs displacement") for n in names)


def test_the_3d_view_is_framed_on_the_platform_and_keeps_labels_off_the_model(
    run_rrd: tuple[Path, dict[str, Any]],
) -> None:
    from rerun.chunk import RrdReader

    path, _ = run_rrd
    reader = RrdReader(path)
    eyes = []
    for chunk in reader.stream(store=reader.blueprints()[-1]):
        if chunk.entity_path.endswith("/EyeControls3D"):
            batch = chunk.to_record_batch()
            eyes.append([np.array(batch.column(f"EyeControls3D:{c}").to_pylist()[0][0])
                         for c in ("position", "look_target")])  # fmt: skip
    # The bench's eye looks at the platform's height band (the accuracy map's at its
    # grid's centre), from about 1.4 m.
    bench = [(eye, look) for eye, look in eyes if 0.2 < look[2] < 0.6]
    assert len(bench) == 1 and len(eyes) == 3
    assert 1.0 < np.linalg.norm(bench[0][0] - bench[0][1]) < 2.0
    # Labels drawn: the leg numbers at the nominal base joints only.
    shown = rrd_column(path, "/world/base/joints/nominal", "Points3D:show_labels")
    assert shown == [[True]]
    for entity, column in (
        ("/world/legs", "LineStrips3D:show_labels"),
        ("/world/base/joints/true", "Points3D:show_labels"),
        ("/world/platform/joint_errors", "Arrows3D:show_labels"),
        ("/world/validation_fk/before", "Arrows3D:show_labels"),
    ):
        values = rrd_column(path, entity, column)
        assert values and all(v == [False] for v in values), entity


def test_charts_hold_the_logged_figures(run_rrd: tuple[Path, dict[str, Any]]) -> None:
    path, logged = run_rrd
    # The leg-residual chart: one marker per pose and leg, where the data put it.
    markers = rrd_column(path, "/charts/leg_residuals/markers", "Points2D:positions")
    pts = np.array(markers[0])
    assert pts.shape == (30 * 6, 2)
    q_mm, r_um = logged["q"] * 1e3, logged["residuals"] * 1e6
    x_axis = Axis.fit("q", q_mm)
    y_axis = Axis.fit("r", r_um, zero=True)
    chart = Chart(x_axis, y_axis, [])
    expected = chart.canvas(q_mm.T.ravel(), r_um.T.ravel())
    assert np.allclose(pts, expected, atol=1e-3)
    # The slope of leg 2 (1 % of the displacement: 10 um per mm) is the fitted line's.
    lines = rrd_column(path, "/charts/leg_residuals/lines", "LineStrips2D:strips")[0]
    (a, b) = np.array(lines[1])
    data = [x_axis.lo + (x_axis.hi - x_axis.lo) * v[0] / 160.0 for v in (a, b)]
    height = 80.0
    values = [y_axis.lo + (y_axis.hi - y_axis.lo) * (1 - v[1] / height) for v in (a, b)]
    assert (values[1] - values[0]) / (data[1] - data[0]) == pytest.approx(10.0, rel=0.02)
    # The convergence chart's text has the decades of the log axis.
    text = rrd_column(path, "/charts/convergence/text", "Points2D:labels")[0]
    assert {"1", "100", "0.01", "residual RMS", "parameter error RMS"} <= set(text)


def test_accuracy_map_colours_the_predicted_std(run_rrd: tuple[Path, dict[str, Any]]) -> None:
    path, logged = run_rrd
    positions, position_std, orientation_std = logged["map"]
    assert positions.shape[0] == position_std.shape[0] > 50
    labels = rrd_column(path, "/accuracy/position/poses", "Points3D:labels")[0]
    assert labels == [f"{v * 1e6:.3g} µm" for v in position_std]
    legend = rrd_column(path, "/accuracy/orientation/legend", "Points3D:labels")[0]
    assert legend[0] == f"{orientation_std.min() * 1e6:.3g} µrad"
    assert legend[4] == f"{orientation_std.max() * 1e6:.3g} µrad"
    assert legend[5] == "grid ±50 mm, home orientation"


def test_predicted_std_is_the_pose_covariance_of_the_parameter_covariance() -> None:
    design = default_design()
    p, R = workspace_grid(design, 0.05, per_axis=3)
    assert p.shape == (27, 3) and np.allclose(R, R[0])
    rng = np.random.default_rng(4)
    A = rng.normal(0.0, 1e-5, (36, 36))
    cov = A @ A.T
    pos, rot = predicted_pose_std(design, cov, 36, p[:4], R[:4])
    # Monte Carlo on first-order FK: parameter draws through J_x^-1 dr/dtheta.
    from calib.mechanism.ik import inverse_jacobian, residual_jacobian

    q = inverse_kinematics(design, p[:4], R[:4])
    S = np.linalg.solve(inverse_jacobian(design, p[:4], R[:4]),
                        residual_jacobian(design, p[:4], R[:4], 36, q))  # fmt: skip
    draws = rng.multivariate_normal(np.zeros(36), cov, 20000)
    dx = np.einsum("nij,kj->kni", S, draws)
    assert np.allclose(pos, np.sqrt((dx[..., :3] ** 2).sum(-1).mean(0)), rtol=0.03)
    assert np.allclose(rot, np.sqrt((dx[..., 3:] ** 2).sum(-1).mean(0)), rtol=0.03)
    with pytest.raises(ValueError, match="covariance"):
        predicted_pose_std(design, cov[:6, :6], 36, p, R)


def test_the_checker_finds_a_view_on_another_timeline(tmp_path: Path) -> None:
    """A first screen once shipped empty: a series on `iteration` in a view of a
    recording whose time panel is on `pose` is empty there."""

    class Old(RecordingFile):
        def _finish(self) -> rrb.Blueprint:
            return rrb.Blueprint(
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin="/identify", name="identification per iteration"),
                    rrb.TextLogView(origin="/log", name="log"),
                ),
                rrb.TimePanel(timeline=POSE_TIMELINE),
            )

    with Old(tmp_path / "old.rrd") as rec:
        rec._at_pose(0, None)
        rec._log("residuals", rr.Scalars(1.0))
        rec._rec.reset_time()
        rec._rec.set_time("iteration", sequence=1)
        rec._log("identify/rms", rr.Scalars(1.0))
        rec._log("log/table", rr.TextLog("x"), static=True)
        rec.close()
    problems = layout_problems(tmp_path / "old.rrd")
    assert "view 'identification per iteration' (TimeSeries at /identify) shows nothing" in problems
    assert "view 'log' (TextLog at /log) shows nothing" in problems


def test_sweep_layout_shows_log_log_charts_with_the_bound(tmp_path: Path) -> None:
    class Config:
        trials = 20

        def digest(self) -> str:
            return "0" * 64

        def to_dict(self) -> dict[str, Any]:
            return {"trials": self.trials}

    rows = []
    for n in (30, 60):
        for sigma in (1e-6, 1e-5, 1e-4):
            for name, ratio in (("paper", 1.3), ("gls", 1.0)):
                bound = 2.0 * sigma * 60 / n
                rows.append({
                    "n_poses": n, "sigma_position": sigma, "estimator": name, "trials": 20,
                    "rmse": ratio * bound, "bound_std": bound, "ratio": ratio, "z_rms": 1.02,
                    "val_position_rms": 0.8 * sigma,
                })  # fmt: skip
    path = tmp_path / "sweep.rrd"
    record_sweep(path, Config(), rows)
    assert layout_problems(path) == []
    views, timeline = read_layout(path)
    assert timeline == SWEEP_TIMELINE
    charts = [v for v in views if v.kind == "2D"]
    assert len(charts) == 6 and all(any(u in v.name for u in UNITS) for v in views)
    text = rrd_column(path, "/charts/n60/rmse/text", "Points2D:labels")[0]
    # Decade ticks in um on both axes, and the bound in the legend.
    assert {"1", "10", "100", "Cramér-Rao bound", "GLS (efficient)"} <= set(text)
    assert "RMSE / bound: gls 1.00-1.00, paper 1.30-1.30 (20 trials per level)" in text
    (table,) = rrd_column(path, "/log/sweep_table", "TextDocument:text")
    assert "   60      1 gls" in table[0]
    assert json.loads(rrd_column(path, "/log/sweep_config", "TextLog:text")[0][0]) == {"trials": 20}


@pytest.mark.parametrize(
    "config",
    [
        RunConfig(seed=2, poses=12, validation=4),
        RunConfig(seed=5, poses=14, validation=4, frame="tracker", model=48, scale_sigma=0.01),
        RunConfig(seed=5, poses=14, validation=4, tracker="points", targets=2),
    ],
    ids=["base", "tracker-frame", "points"],
)
def test_a_run_recording_opens_on_a_layout_without_empty_views(
    tmp_path: Path, config: RunConfig
) -> None:
    import dataclasses

    path = tmp_path / "run.rrd"
    run_experiment(dataclasses.replace(config, recording=path))
    assert layout_problems(path) == []
    views, _ = read_layout(path)
    scene = next(v for v in views if v.name.startswith("bench [m]"))
    shown = shown_entities(path)[scene.name]
    assert "/world/legs" in shown and "/world/validation_fk/before" not in shown
    assert (f"/{TRACKER_FRAME}/true" in shown) == (config.frame == "tracker")
    if config.tracker == "points":
        assert f"reflectors {TIMES}" in scene.name and "/world/platform/targets/errors" in shown
