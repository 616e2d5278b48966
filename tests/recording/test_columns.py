"""Per-pose content logged as columns holds the rows the per-pose `rr.log` loop logs:
the same entities, components, values, and pose and sim_time timelines."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bench.recording import POSE_TIMELINE, SIM_TIMELINE, Recorder, read_rows
from bench.recording.rows import log_point_readings_by_row, log_poses_by_row
from calib.mechanism.design import default_design
from calib.mechanism.rotations import rpy_to_matrix

PER_POSE = ("/world/platform", "/world/legs", "/world/tracker_frame/true/measured", "/world/pts")
# Rerun adds its wall clock to every `rr.log` row (not to columns): not the recording's.
WALL_CLOCK = "log_time"


def _poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    p = np.array([0.0, 0.0, 0.55]) + rng.uniform(-0.04, 0.04, (n, 3))
    return p, rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))


def _record(path: Path, by_row: bool) -> dict[str, int]:
    """A small run's per-pose content: 9 calibration poses with tracker readings in the
    tracker's frame and point readings of 2 reflectors, then 4 validation poses."""
    rng = np.random.default_rng(11)
    design = default_design()
    n, m = 9, 4
    p, R = _poses(rng, n + m)
    clock = np.cumsum(rng.uniform(0.05, 0.2, n + m))
    measured_p, measured_R = _poses(rng, n)
    points = rng.normal(0.0, 0.3, (n, 2, 3))
    calibration = (0, design, p[:n], R[:n], clock[:n], measured_p, measured_R)
    validation = (n, design, p[n:], R[n:], clock[n:])
    measured = "world/tracker_frame/true/measured"
    with Recorder(path) as rec:
        if by_row:
            log_poses_by_row(rec, *calibration, measured_entity=measured)
            log_point_readings_by_row(rec, 0, points, clock[:n], "world/pts")
            log_poses_by_row(rec, *validation, label="validation ")
        else:
            rec.log_poses(*calibration, measured_entity=measured)
            rec.log_point_readings(0, points, clock[:n], "world/pts")
            rec.log_poses(*validation, label="validation ")
        rows = rec.close().rows
    return {e: k for e, k in rows.items() if e in PER_POSE}


def _content(path: Path) -> tuple[dict[str, list[dict[str, Any]]], set[str]]:
    """Per per-pose entity its rows in pose order (every column but the wall clock), and
    the timelines found on them."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict[str, Any]]] = {}
    timelines: set[str] = set()
    for chunk in RrdReader(path).stream():
        if chunk.entity_path not in PER_POSE:
            continue
        timelines.update(chunk.timeline_names)
        record = chunk.to_record_batch()
        # Times as integers (sim_time in ns: the whole resolution), components as stored.
        batch = {c: record.column(c).cast("int64").to_pylist()
                 for c in (POSE_TIMELINE, SIM_TIMELINE) if c in record.schema.names}  # fmt: skip
        batch |= {c: record.column(c).to_pylist() for c in record.schema.names if ":" in c}
        out.setdefault(chunk.entity_path, []).extend(
            {c: v[i] for c, v in batch.items()} for i in range(chunk.num_rows)
        )
    for rows in out.values():
        rows.sort(key=lambda r: r[POSE_TIMELINE])
    return out, timelines - {WALL_CLOCK}


def test_columns_hold_the_rows_of_the_per_pose_loop(tmp_path: Path) -> None:
    columns_rows = _record(tmp_path / "columns.rrd", by_row=False)
    loop_rows = _record(tmp_path / "loop.rrd", by_row=True)
    assert columns_rows == loop_rows
    assert columns_rows["/world/legs"] == 13 and columns_rows["/world/pts"] == 9
    columns, columns_timelines = _content(tmp_path / "columns.rrd")
    loop, loop_timelines = _content(tmp_path / "loop.rrd")
    assert columns_timelines == loop_timelines == {POSE_TIMELINE, SIM_TIMELINE}
    assert sorted(columns) == sorted(loop) == sorted(PER_POSE)
    for entity in PER_POSE:
        assert [sorted(r) for r in columns[entity]] == [sorted(r) for r in loop[entity]], entity
        assert columns[entity] == loop[entity], entity
    # What the rows hold, read back: six leg strips per pose with their labels, the
    # bench clock to the nanosecond, one tracker reading per calibration pose.
    legs = columns["/world/legs"]
    assert [r[POSE_TIMELINE] for r in legs] == list(range(13))
    assert all(len(r["LineStrips3D:strips"]) == 6 for r in legs)
    assert legs[12]["LineStrips3D:labels"][0] == "validation leg 1"
    assert legs[0]["LineStrips3D:show_labels"] == [False]
    readings = columns["/world/tracker_frame/true/measured"]
    assert len(readings) == 9 and readings[0]["TransformAxes3D:axis_length"] == [np.float32(0.08)]
    # The rows the Recorder counts are the rows in the file.
    in_file = read_rows(tmp_path / "columns.rrd")[0]
    assert {e: k for e, k in in_file.items() if e in PER_POSE} == columns_rows


def test_an_empty_batch_logs_no_rows(tmp_path: Path) -> None:
    design = default_design()
    with Recorder(tmp_path / "e.rrd") as rec:
        rec.log_poses(0, design, np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0))
        rec.log_point_readings(0, np.zeros((0, 2, 3)), None, "world/pts")
        rows = rec.close().rows
    assert not any(e in rows for e in PER_POSE)
    assert rows.get("/world/pts_all") == 1
