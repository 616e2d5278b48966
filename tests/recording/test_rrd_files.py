"""Rerun recordings: written atomically, read back with RrdReader (entities, timelines, rows)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.recording import TIMELINES, Recorder, magnification, read_rows
from bench.recording.recorder import JOINT_ARROW_LENGTH
from calib.mechanism.design import default_design
from calib.mechanism.rotations import rpy_to_matrix


def _log_everything(rec: Recorder, n: int, m: int) -> None:
    rng = np.random.default_rng(0)
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    rec.log_text("config", "seed 0")
    factor = rec.log_designs({"nominal": nominal, "true": true, "identified": true})
    # Joint errors on a 1-2-5 series, their largest arrow at most JOINT_ARROW_LENGTH.
    errors = np.concatenate(
        [true.base_joints - nominal.base_joints, true.platform_joints - nominal.platform_joints]
    )
    assert factor == magnification(errors, JOINT_ARROW_LENGTH, (1.0, 2.0, 5.0))
    longest = factor * float(np.max(np.linalg.norm(errors, axis=1)))
    assert JOINT_ARROW_LENGTH / 2.5 < longest <= JOINT_ARROW_LENGTH
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.03, 0.03, (n + m, 3))
    R = rpy_to_matrix(rng.uniform(-0.05, 0.05, (n + m, 3)))
    rec.log_poses(0, true, p[:n], R[:n], np.arange(n) * 0.1, p[:n] + 1e-5, R[:n])
    rec.log_measured_cloud(p[:n])
    rec.log_iterations([1e-3, 1e-6, 1e-12], [2e-3, 1e-6, 1e-14])
    rec.log_parameter_errors(rng.normal(0, 1e-3, 36), rng.normal(0, 1e-12, 36), 3)
    rec.log_residuals(0, rng.normal(0, 1e-6, (n, 6)))
    rec.log_poses(n, true, p[n:], R[n:], label="validation ")
    rec.log_validation("fk", n, p[n:], rng.normal(0, 1e-3, (m, 6)), rng.normal(0, 1e-13, (m, 6)))
    rec.log_text("table", "the table")


def test_recording_reads_back_with_the_logged_rows(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "run.rrd"
    n, m = 7, 4
    with Recorder(path) as rec:
        _log_everything(rec, n, m)
        info = rec.close()
    assert info.path == path
    rows, timelines = read_rows(path)
    assert set(TIMELINES) <= timelines
    logged = info.rows
    assert rows == logged
    assert logged["/world/legs"] == n + m
    assert logged["/world/platform"] == n + m
    assert logged["/world/tracker"] == n
    assert logged["/identify/residual_rms_um"] == 3
    assert logged["/residuals/legs_um"] == n + 1  # the static series names row, then n rows
    assert logged["/validation/fk/after/position_mm"] == m + 1
    assert logged["/log/table"] == 1
    # Charts drawn on close, four entities each (bench.recording.chart).
    assert logged["/charts/convergence/text"] == 1
    assert logged["/charts/leg_residuals/markers"] == 1
    assert logged["/charts/validation/lines"] == 1
    # The default blueprint travels in the same file, in its own store.
    from rerun.chunk import RrdReader

    assert len(RrdReader(path).blueprints()) == 1
    # No temporary file is left beside the recording.
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.rrd"]


def test_scalars_keep_float64_precision(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    path = tmp_path / "r.rrd"
    with Recorder(path) as rec:
        rec.log_iterations([1.234567890123e-13, 1e-3], [0.0, 0.0])
    chunks = (
        RrdReader(path)
        .stream()
        .filter(content="/identify/residual_rms_um", components="Scalars:scalars")
        .to_chunks()
    )
    values = [v[0] for c in chunks for v in c.to_record_batch().to_pydict()["Scalars:scalars"]]
    # Logged in um: 1.234567890123e-13 m is 1.234567890123e-7 um, exact to float64 round-off.
    assert values == [1.234567890123e-13 * 1e6, 1e-3 * 1e6]


def test_failure_leaves_no_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.rrd"
    with pytest.raises(RuntimeError, match="boom"), Recorder(path) as rec:
        rec.log_text("config", "x")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_magnification_is_a_power_of_ten() -> None:
    assert magnification(np.array([[1e-3, 0.0, 0.0]])) == pytest.approx(10.0)
    assert magnification(np.array([[3e-13, 0.0, 0.0]])) == pytest.approx(1e11)
    assert magnification(np.zeros((2, 3))) == 1.0
    # A 1-2-5 series: the largest factor that keeps the arrow within the target.
    steps = (1.0, 2.0, 5.0)
    assert magnification(np.array([[7.9e-3, 0, 0]]), 0.2, steps) == pytest.approx(20.0)
    assert magnification(np.array([[3e-4, 0, 0]]), 0.2, steps) == pytest.approx(500.0)
    assert magnification(np.array([[1e-3, 0, 0]]), 0.2, steps) == pytest.approx(200.0)


def test_point_readings_and_targets_are_logged_where_they_belong(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n, m = 5, 3
    with Recorder(tmp_path / "p.rrd") as rec:
        rec.log_point_readings(0, rng.normal(0.0, 1.0, (n, m, 3)), np.arange(n) * 0.1, "world/pts")
        c = rng.normal(0.0, 0.1, (m, 3))
        factor = rec.log_targets({"nominal": c + 3e-3, "true": c, "identified": c + 1e-9})
        rec.log_target_errors([(f"target {k + 1}", 3e-3, 1e-9, 2e-9) for k in range(m)], 4)
        rec.log_residuals(0, rng.normal(0.0, 1e-6, (n, 3 * m)), points=True)
        info = rec.close()
    assert factor == magnification(np.full((m, 3), 1e-9))
    rows = info.rows
    assert rows["/world/pts"] == n and rows["/world/pts_all"] == 1
    assert all(rows[f"/world/platform/targets/{k}"] == 1 for k in ("nominal", "true", "errors"))
    assert rows["/identify/targets/target_3_error_um"] == 2
    assert rows["/identify/targets/target_3_predicted_um"] == 1
    assert rows["/residuals/points_um"] == n + 1 and "/residuals/legs_um" not in rows
    assert read_rows(tmp_path / "p.rrd")[0] == rows


def test_leg_displacements_given_replace_the_drawn_ones(tmp_path: Path) -> None:
    from bench.recording.readback import layout_problems

    rng = np.random.default_rng(5)
    nominal = default_design()
    p = np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.02, 0.02, (8, 3))
    R = rpy_to_matrix(rng.uniform(-0.05, 0.05, (8, 3)))
    q = np.tile(np.linspace(0.05, 0.15, 8)[:, None], (1, 6))
    with Recorder(tmp_path / "q.rrd") as rec:
        rec.log_designs({"nominal": nominal, "true": nominal})
        rec.log_poses(0, nominal, p, R)
        rec.log_leg_displacements(0, q)
        rec.log_residuals(0, rng.normal(0.0, 1e-6, (8, 6)))
        rec.close()
    from rerun.chunk import RrdReader

    chunks = RrdReader(tmp_path / "q.rrd").stream().filter(content="/charts/leg_residuals/text")
    (labels,) = [c.to_record_batch().column("Points2D:labels").to_pylist()[0] for c in chunks]
    # The x axis spans the displacements given (50..150 mm), not the drawn poses' ones.
    assert {"50", "100", "150"} <= set(labels) and "200" not in labels
    assert layout_problems(tmp_path / "q.rrd") == []
