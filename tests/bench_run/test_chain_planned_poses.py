"""`bench run --architecture pus|rss` with planned calibration poses: a plan CSV's
(`--plan`), planned in the run (the default, `--plan-poses K`), or the random ones
before; bad plans refused in one line before anything is written; the recording draws a plan
CSV's poses and its sidecar's trace."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from bench.cli import main
from bench.recording.readback import layout_problems
from bench.run.chain_run import ChainRunConfig, run_chain_experiment
from bench.run.planned import PLANNED_IN_RUN
from calib.cli.main import main as calib_main
from calib.files.chain_json import write_chain_design
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss_design import rss_design
from calib.observations.poses import read_csv
from tests.rrd_read import rrd_column

PLAN = ["--candidates", "400", "--random-sets", "10", "--restarts", "2", "--validation", "20"]


def _run(argv: list[str], entry: object = main) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = entry(argv, out, err)  # type: ignore[operator]
    return code, out.getvalue(), err.getvalue()


def test_a_run_with_a_plan_commands_its_poses(tmp_path: Path) -> None:
    nominal = tmp_path / "rss.json"
    write_chain_design(rss_design(), nominal)
    plan = tmp_path / "plan.csv"
    argv = ["plan", "--nominal", str(nominal), "--poses", "14", "--out", str(plan), *PLAN]
    code, _, err = _run(argv, calib_main)
    assert code == 0, err
    rrd = tmp_path / "run" / "run.rrd"
    code, _, err = _run(
        ["run", "--architecture", "rss", "--plan", str(plan), "--noise-pos", "0",
         "--noise-rot", "0", "--validation", "4", "--save", str(rrd)]
    )  # fmt: skip
    assert code == 0, err
    # Noise-free, ideal encoders: the actuators settle at the plan's commands (the
    # nominal IK of its poses), which the hidden errors turn into poses near the plan's.
    planned, measured = read_csv(plan), read_csv(tmp_path / "run" / "run.csv")
    np.testing.assert_allclose(measured.encoders, planned.encoders, rtol=0, atol=1e-10)
    assert np.max(np.abs(measured.positions - planned.positions)) < 0.01  # hidden mm errors
    summary = json.loads((tmp_path / "run" / "run.summary.json").read_text())
    assert summary["poses"] == 14
    assert summary["calibration_poses"]["source"] == str(plan)
    assert summary["calibration_poses"]["settings"]["architecture"] == "RSS"
    # The recording draws the plan's poses and its sidecar's criterion per exchange pass.
    assert layout_problems(rrd) == []
    (origins,) = rrd_column(rrd, "/world/plan/planned/origins", "Points3D:positions")
    np.testing.assert_allclose(np.asarray(origins), planned.positions, rtol=0, atol=1e-6)
    assert rrd_column(rrd, "/plan/criterion_um/start_0", "Scalars:scalars")
    ((log,),) = rrd_column(rrd, "/log/plan", "TextLog:text")
    assert f"plan: 14 calibration poses, {plan}" in log
    assert "exchange trace from the plan's sidecar" in log


def test_a_plan_for_another_machine_is_refused_naming_the_row(tmp_path: Path) -> None:
    design = default_pus_design()
    other = tmp_path / "other.json"
    write_chain_design(dataclasses.replace(design, rod_lengths=design.rod_lengths + 1e-3), other)
    plan = tmp_path / "plan.csv"
    code, _, err = _run(
        ["plan", "--nominal", str(other), "--poses", "12", "--out", str(plan), *PLAN], calib_main
    )
    assert code == 0, err
    rrd = tmp_path / "run" / "run.rrd"
    code, out, err = _run(["run", "--architecture", "pus", "--plan", str(plan), "--save", str(rrd)])
    assert code == 2 and not out
    assert err.startswith(f"error: {plan}: line 2: q1 = ") and err.count("\n") == 1, err
    assert "m: a plan made for another nominal design" in err
    assert not (tmp_path / "run").exists()
    code, _, err = _run(
        ["run", "--architecture", "pus", "--plan-poses", "20", "--poses", "30", "--save",
         str(rrd)]
    )  # fmt: skip
    assert code == 2
    assert err == "error: --poses: --plan-poses plans 20 poses, not 30; drop --poses\n"


def test_the_default_poses_are_planned_and_identify_better_than_random(tmp_path: Path) -> None:
    """The chain default (planned over the stroke) against the random poses of the
    +-10 % box on the same machine and noise: measured over five seeds at 50 poses the
    condition number is 12x (PUS) and 11x (RSS) smaller (benchmarks/chain_pose_choice.py);
    here one seed at 30 poses, a factor 5 asked for."""
    figures = {}
    for choice in ("planned", "random"):
        config = ChainRunConfig(
            "PUS", 54, seed=1, poses=30, validation=4, pose_choice=choice,
            recording=tmp_path / choice / "run.rrd",
        )  # fmt: skip
        result, _, files = run_chain_experiment(config)
        assert result.identification is not None
        summary = json.loads(files["summary"].read_text())
        figures[choice] = (result.identification.condition_number, summary)
    planned, random = figures["planned"], figures["random"]
    assert planned[1]["calibration_poses"]["source"] == PLANNED_IN_RUN
    assert random[1]["calibration_poses"] == {"source": "random"}
    assert planned[0] < random[0] / 5
    lengths = [f[1]["figures"]["parameters"]["lengths"]["after"]["rms"] for f in (planned, random)]
    assert lengths[0] < lengths[1] / 3
