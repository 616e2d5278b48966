"""`bench run --plan PLAN.csv` and `--plan-poses K`: planned calibration poses on the bench.

The plan's poses are commanded through the nominal IK as random poses are; bad plans
are refused in one line; the table, summary and recording carry the predicted accuracy
beside the achieved one, the planned poses and the exchange's criterion per iteration.
"""

from __future__ import annotations

import dataclasses
import io
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import main
from bench.recording import read_rows
from bench.run.campaign import read_plan
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from bench.run.planned import PlannedPoses
from calib.cli.main import main as calib_main
from calib.files.design_json import design_to_dict
from calib.files.plan_csv import write_plan
from calib.mechanism.design import default_design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import quat_to_matrix, rotvec_to_matrix
from calib.observations.poses import read_csv
from calib.planning.candidates import PoseSet
from tests.rrd_read import rrd_column

NOISE_FREE: dict[str, Any] = {"noise_pos": 0.0, "noise_rot": 0.0}
# A pose of another assembly mode: its nominal legs are inside the stroke (10-19 cm of
# 0-20 cm), but the nominal FK of them from home lands 1.2 rad away (found by a seeded
# search over +-0.3 m, +-1.5 rad about home).
OTHER_MODE = (np.array([-0.041, -0.274, 0.387]), np.array([-1.209, 1.019, -0.292]))


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 24-pose D-optimal plan of the default design by `python -m calib plan`."""
    folder = tmp_path_factory.mktemp("plan")
    nominal = folder / "nominal.json"
    nominal.write_text(json.dumps(design_to_dict(default_design())))
    argv = [
        "plan", "--nominal", str(nominal), "--poses", "24", "--out", str(folder / "plan.csv"),
        "--candidates", "400", "--random-sets", "20", "--restarts", "2", "--validation", "50",
    ]  # fmt: skip
    assert calib_main(argv, io.StringIO(), io.StringIO()) == 0
    return folder


@pytest.fixture(scope="module")
def plan(plan_dir: Path) -> PlannedPoses:
    return read_plan(plan_dir / "plan.csv", default_design())


def _table_numbers(text: str, title: str) -> list[list[float]]:
    """The numbers of the rows of the table block that starts at `title` ('-' is nan)."""
    block = text[text.index(title) :].splitlines()[2:]
    rows = []
    for line in block:
        cells = line[16:].split()
        if len(cells) != 4:
            break
        rows.append([float("nan") if c == "-" else float(c) for c in cells])
    return rows


def test_a_run_with_a_plan_commands_exactly_its_poses(plan_dir: Path, plan: PlannedPoses) -> None:
    written = read_csv(plan_dir / "plan.csv")
    # A perfect machine (no hidden errors), gravity off, noise-free: the platform settles
    # at the planned poses to the settle tolerance (1e-13 m on loop gaps and legs, spread
    # into the pose by cond(J_x) of ~10-100: 1e-11 m and rad).
    zero: dict[str, Any] = {"joint_sigma": 0.0, "offset_sigma": 0.0, "scale_sigma": 0.0}
    r = run_experiment(RunConfig(plan=plan, validation=3, recording=None, **zero, **NOISE_FREE))
    assert r.config.poses == len(plan) == 24
    # The plan's q columns: recomputed from the quaternions, so to a few ulp of 0.6 m legs.
    assert np.max(np.abs(r.calibration.commands - written.encoders)) <= 1e-14
    assert np.max(np.abs(r.calibration.positions - plan.positions)) <= 1e-11
    R_settled = quat_to_matrix(r.calibration.quaternions)
    assert np.max(np.abs(R_settled - quat_to_matrix(plan.quaternions))) <= 1e-11
    # The default machine: the same commands, and where the true machine goes with them.
    r = run_experiment(RunConfig(plan=plan, validation=3, recording=None, **NOISE_FREE))
    assert np.max(np.abs(r.calibration.commands - written.encoders)) <= 1e-14
    fk = forward_kinematics(r.platform.true, r.calibration.commands)
    assert np.max(np.abs(r.calibration.positions - fk.positions)) <= 1e-11
    assert 1e-4 < np.max(np.abs(r.calibration.positions - plan.positions)) < 2e-2  # mm errors


def test_cli_plan_run_shows_predicted_beside_achieved_and_records_the_plan(
    plan_dir: Path, tmp_path: Path
) -> None:
    rrd = tmp_path / "run.rrd"
    out, err = io.StringIO(), io.StringIO()
    argv = ["run", "--plan", str(plan_dir / "plan.csv"), "--validation", "5", "--save", str(rrd)]
    assert main(argv, out, err) == 0, err.getvalue()
    text = out.getvalue()
    assert "measuring planned poses: 24/24 done" in err.getvalue()
    summary = json.loads((tmp_path / "run.summary.json").read_text())
    figures = summary["figures"]["plan"]
    # The printed table holds the summary's figures to its print precision (%.3e).
    printed = _table_numbers(text, "Predicted (planner) vs achieved")
    keys = ["parameter_rms_mm", "position_rms_mm", "position_worst_mm", "rotation_rms_rad",
            "rotation_worst_rad"]  # fmt: skip
    assert len(printed) == len(keys)
    for row, key in zip(printed, keys, strict=True):
        for value, column in zip(row, ("predicted", "random_median", "achieved", "bench"),
                                 strict=True):  # fmt: skip
            if np.isnan(value):
                assert key not in figures[column], (key, column)
            else:
                assert value == pytest.approx(figures[column][key], rel=5e-4, abs=0.0)
    # Predicted: the planner's own figure for these poses (same noise, model, frame): its
    # rms parameter std does not depend on validation poses, so it agrees to round-off.
    meta = json.loads((plan_dir / "plan.meta.json").read_text())["plan"]
    assert figures["predicted"]["parameter_rms_mm"] == pytest.approx(
        meta["figures"]["rms_parameter_std"] * 1e3, rel=1e-9
    )
    # Achieved: the parameter error RMS of the usual table.
    assert (
        figures["achieved"]["parameter_rms_mm"] == summary["figures"]["parameters"]["after"]["rms"]
    )
    assert summary["config"]["plan"]["source"] == str(plan_dir / "plan.csv")
    assert summary["config"]["poses"] == 24 and "plan" in summary["seeds"]
    assert summary["plan"]["trace_iterations"] == len(meta["trace"])

    rows, timelines = read_rows(rrd)
    assert rows == summary["recording_rows"] and "exchange" in timelines
    scene = ("origins", "outlines", "axes")
    for entity in [*(f"/world/plan/planned/{e}" for e in scene), "/world/plan/random_validation",
                   "/log/plan"]:  # fmt: skip
        assert rows[entity] == 1, entity
    (origins,) = rrd_column(rrd, "/world/plan/planned/origins", "Points3D:positions")
    assert np.allclose(origins, read_csv(plan_dir / "plan.csv").positions, rtol=0, atol=1e-6)
    for start in sorted({t["restart"] for t in meta["trace"]}):
        entity = f"/plan/criterion_um/start_{start}"
        recorded = [v[0] for v in rrd_column(rrd, entity, "Scalars:scalars")]
        expected = [t["criterion"] * 1e6 for t in meta["trace"] if t["restart"] == start]
        assert recorded == pytest.approx(expected, rel=1e-12)
        assert rrd_column(rrd, entity, "exchange") == [
            t["iteration"] for t in meta["trace"] if t["restart"] == start
        ]
    ((log,),) = rrd_column(rrd, "/log/plan", "TextLog:text")
    assert "exchange trace from the plan's sidecar" in log


def test_a_plan_csv_alone_is_commanded_and_the_recording_says_it_has_no_trace(
    plan_dir: Path, tmp_path: Path
) -> None:
    shutil.copy(plan_dir / "plan.csv", tmp_path / "bare.csv")
    plan = read_plan(tmp_path / "bare.csv", default_design())
    assert plan.trace is None and plan.settings == {}
    rrd = tmp_path / "out" / "run.rrd"
    r = run_experiment(RunConfig(plan=plan, validation=3, recording=rrd))
    assert not any(e.startswith("/plan/") for e in r.recording_rows)
    ((text,),) = rrd_column(rrd, "/log/plan", "TextLog:text")
    assert "no exchange trace: the run has only the plan CSV" in text


def test_without_a_plan_nothing_changes(tmp_path: Path) -> None:
    r = run_experiment(RunConfig(poses=12, validation=3, recording=tmp_path / "run.rrd"))
    summary = r.summary()
    assert "plan" not in summary and "plan" not in summary["figures"]
    assert "plan" not in summary["seeds"] and summary["config"]["plan"] is None
    assert "Predicted" not in r.table
    assert not any("plan" in entity for entity in r.recording_rows)


def test_plan_poses_plans_in_the_run_and_writes_a_plan_that_repeats_it(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    r = run_experiment(RunConfig(plan_poses=16, validation=3, recording=rrd, seed=4))
    assert r.plan is not None and r.plan.trace is not None and r.plan.trace.exchanges is not None
    assert r.files is not None and r.files.plan == tmp_path / "run.plan.csv"
    assert r.config.poses == 16
    # Planned by calib.planning.poses for the run's noise: the prediction's parameter std is
    # the figure the exchange reached (reported D-criterion is not it; the figures are).
    again = read_plan(tmp_path / "run.plan.csv", default_design())
    assert np.array_equal(again.positions, r.plan.positions)
    assert again.trace is not None
    assert np.array_equal(again.trace.criterion, r.plan.trace.criterion)
    assert r.recording_rows["/plan/exchanges/start_0"] >= 2
    r2 = run_experiment(RunConfig(plan=again, validation=3, recording=None, seed=4))
    assert np.array_equal(r2.calibration.positions, r.calibration.positions)


def _write(path: Path, p: np.ndarray, R: np.ndarray, design: Any = None) -> Path:
    write_plan(path, design or default_design(), PoseSet(p, R))
    return path


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("stroke", "line 4: leg "),
        ("design", "line 2: q1 = "),
        ("other_mode", "line 3: not reachable from home"),
        ("measurements", "is not a plan (measurements?)"),
        ("count", "says 99 poses"),
        ("trace", "plan.trace[1]: expected numbers restart, iteration, criterion"),
        ("model", "the plan's 7 poses: need at least 9 calibration poses for model 48"),
        ("poses", "--poses: --plan"),
        ("both", "argument --plan-poses: not allowed with argument --plan"),
        ("overwrite", "the run would overwrite the plan with its measurements file"),
        ("missing", "nope.csv"),
    ],
)
def test_bad_plans_exit_2_with_one_line_and_no_files(
    plan_dir: Path, tmp_path: Path, case: str, message: str
) -> None:
    src = read_csv(plan_dir / "plan.csv")
    p, R = src.positions.copy(), src.rotations.copy()
    bad = tmp_path / "in" / "bad.csv"
    bad.parent.mkdir()
    extra: list[str] = []
    save = tmp_path / "out" / "run.rrd"
    if case == "stroke":
        p[2, 2] += 0.2  # 20 cm up: beyond the top of the 20 cm stroke
        _write(bad, p, R)
    elif case == "design":
        other = default_design()  # base joint centres 1 mm off
        moved = other.base_joints + np.array([1e-3, 0.0, 0.0])
        _write(bad, p, R, dataclasses.replace(other, base_joints=moved))
    elif case == "other_mode":
        p[1], R[1] = OTHER_MODE[0], rotvec_to_matrix(OTHER_MODE[1][None])[0]
        assert np.all(inverse_kinematics(default_design(), p[1:2], R[1:2]) >= 0.01)
        _write(bad, p, R)
    elif case in ("measurements", "count", "trace", "model"):
        shutil.copy(plan_dir / "plan.csv", bad)
        meta = json.loads((plan_dir / "plan.meta.json").read_text())
        if case == "measurements":
            meta = {"frame": "base", "noise": {"sigma_position": 1e-5}}
        elif case == "count":
            meta["plan"]["poses"] = 99
        elif case == "trace":
            meta["plan"]["trace"][1] = {"restart": 0, "iteration": "one"}
        else:
            write_plan(bad, default_design(), PoseSet(p[:7], R[:7]))
            meta = None
            extra = ["--model", "48"]
        if meta is not None:
            (bad.parent / "bad.meta.json").write_text(json.dumps(meta))
    elif case in ("poses", "both"):
        shutil.copy(plan_dir / "plan.csv", bad)
        extra = ["--poses", "30"] if case == "poses" else ["--plan-poses", "12"]
    elif case == "overwrite":
        shutil.copy(plan_dir / "plan.csv", bad)
        save = bad.with_suffix(".rrd")
    else:
        bad = tmp_path / "in" / "nope.csv"
    before = sorted(bad.parent.iterdir())
    out, err = io.StringIO(), io.StringIO()
    argv = ["run", "--plan", str(bad), "--validation", "3", "--save", str(save), *extra]
    assert main(argv, out, err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    if case != "both":  # argparse names the options
        assert str(bad) in lines[0] or str(bad.with_name("bad.meta.json")) in lines[0]
    assert not (tmp_path / "out").exists()
    assert sorted(bad.parent.iterdir()) == before
