"""`calib plan` and calib.plan on PUS and RSS nominals: the plan CSV, the library call
against the command, the criteria, the tracker frame, --evaluate and bad input."""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import calib
from calib.cli.main import main
from calib.errors import InputError
from calib.files.chain_json import write_chain_design
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign, default_pus_design
from calib.mechanism.chains.rss_design import RssDesign, rss_design
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import read_csv, write_csv
from calib.planning.candidates import PoseSet, in_box
from calib.planning.chain_information import chain_measurements, chain_planning_frames

DESIGNS: dict[str, Callable[[], PusDesign | RssDesign]] = {
    "pus": default_pus_design,
    "rss": rss_design,
}
SMALL = ["--candidates", "300", "--random-sets", "20", "--restarts", "2", "--seed", "3"]


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(["plan", *argv], out, err)
    return code, out.getvalue(), err.getvalue()


def _nominal(kind: str, folder: Path) -> Path:
    path = folder / f"{kind}.json"
    write_chain_design(DESIGNS[kind](), path)
    return path


def _row(text: str, label: str) -> list[float]:
    """The numbers of the figures table's row `label`."""
    line = next(x for x in text.splitlines() if label in x)
    return [float(v) for v in line.split(label)[1].split()]


@pytest.mark.parametrize("kind", sorted(DESIGNS))
def test_plan_writes_poses_and_the_nominal_actuator_commands(kind: str, tmp_path: Path) -> None:
    nominal = _nominal(kind, tmp_path)
    plan = tmp_path / "plan.csv"
    code, out, err = _run(["--nominal", str(nominal), "--poses", "15", "--out", str(plan), *SMALL])
    assert code == 0, err
    m = read_csv(plan)
    assert m.positions.shape == (15, 3)
    chains = chains_of(DESIGNS[kind]())
    q = chains.inverse_kinematics(m.positions, quat_to_matrix(m.quaternions))
    np.testing.assert_allclose(m.encoders, q, rtol=0, atol=1e-12)
    assert f"{kind.upper()} (q in {'m' if kind == 'pus' else 'rad'})" in out
    meta = json.loads(plan.with_name("plan.meta.json").read_text())["plan"]
    assert meta["architecture"] == kind.upper() and meta["model"] == chains.model
    # The planned set scores itself when evaluated: the same figures, O1-O5 and names.
    code, text, err = _run(["--nominal", str(nominal), "--evaluate", str(plan), *SMALL])
    assert code == 0, err
    assert _row(text, "this set") == _row(out, "planned (D)")
    assert "condition number" in text and ("e1t1" in text or "w1t1" in text or "a1" in text)


@pytest.mark.parametrize("kind", sorted(DESIGNS))
def test_the_library_call_writes_the_commands_plan(kind: str, tmp_path: Path) -> None:
    nominal = _nominal(kind, tmp_path)
    by_cli = tmp_path / "cli.csv"
    code, _, err = _run(["--nominal", str(nominal), "--poses", "14", "--out", str(by_cli), *SMALL])
    assert code == 0, err
    design = calib.read_design(nominal)
    planned = calib.plan(design, 14, candidates=300, random_sets=20, restarts=2, seed=3)
    by_api = tmp_path / "api.csv"
    assert planned.to_csv(by_api) == [by_api, tmp_path / "api.meta.json"]
    assert by_api.read_bytes() == by_cli.read_bytes()
    assert (tmp_path / "api.meta.json").read_bytes() == (tmp_path / "cli.meta.json").read_bytes()


@pytest.mark.parametrize(("kind", "frame"), [("pus", "base"), ("rss", "tracker")])
def test_d_optimal_beats_the_random_median(kind: str, frame: str, tmp_path: Path) -> None:
    nominal = calib.read_design(_nominal(kind, tmp_path))
    planned = calib.plan(nominal, 24, frame=frame, candidates=600, random_sets=40, seed=1)
    plan, context = planned.plans[0], planned.context
    assert context.space.size == context.space.model  # tracker frame: P - 12 coordinates
    median = plan.random.median
    assert plan.figures.rms_parameter_std < median.rms_parameter_std / 1.5
    assert plan.figures.worst_position_std < median.worst_position_std / 1.5
    assert np.all(in_box(context.home, context.options.box, plan.poses))


def test_the_a_criterion_plans_a_smaller_pose_error_than_d(tmp_path: Path) -> None:
    nominal = calib.read_design(_nominal("rss", tmp_path))
    a, d = (
        calib.plan(
            nominal, 20, frame="tracker", criterion=c, candidates=600, random_sets=20, seed=2
        )
        for c in ("a", "d")
    )
    # A-optimal minimises the mean predicted (weighted) pose variance over the box.
    a_plan, d_plan = a.plans[0], d.plans[0]
    assert a_plan.figures.rms_position_std < d_plan.figures.rms_position_std
    assert a_plan.figures.rms_position_std < a_plan.random.median.rms_position_std


def test_evaluate_in_the_tracker_frame_registers_the_frames(tmp_path: Path) -> None:
    """A tracker-frame campaign of the planned poses scores like the plan."""
    nominal = _nominal("pus", tmp_path)
    plan = tmp_path / "plan.csv"
    argv = ["--nominal", str(nominal), *SMALL, "--frame", "tracker"]
    code, out, err = _run([*argv, "--poses", "12", "--out", str(plan)])
    assert code == 0, err
    m = read_csv(plan)
    chains = chains_of(default_pus_design())
    poses = PoseSet(m.positions, quat_to_matrix(m.quaternions))
    data = chain_measurements(chains, poses, chain_planning_frames(chains))
    cal = tmp_path / "cal.csv"
    write_csv(data, cal)
    code, text, err = _run([*argv, "--evaluate", str(cal), "--poses-frame", "tracker"])
    assert code == 0, err
    assert "frames registered" in text
    np.testing.assert_allclose(_row(text, "this set"), _row(out, "planned (D)"), rtol=2e-3)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--model", "54"], "error: model: 54 does not fit the nominal's architecture RSS"),
        (["--poses", "5"], "error: poses: 5 poses give 30 residuals for 66 parameters"),
        (["--tracker", "points"], "error: --tracker points: the RSS nominal plans for a pose"),
        (["--terms", "backlash"], "error: --terms: not planned for the RSS nominal yet"),
    ],
)
def test_bad_options_are_one_line_errors_writing_nothing(
    extra: list[str], message: str, tmp_path: Path
) -> None:
    nominal = _nominal("rss", tmp_path)
    plan = tmp_path / "plan.csv"
    argv = ["--nominal", str(nominal), "--out", str(plan), *SMALL, *extra]
    if "--poses" not in extra:
        argv += ["--poses", "15"]
    code, out, err = _run(argv)
    assert code == 2
    assert err.startswith(message) and err.count("\n") == 1, err
    assert out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rss.json"]


def test_the_library_refuses_a_model_of_another_architecture(tmp_path: Path) -> None:
    nominal = calib.read_design(_nominal("pus", tmp_path))
    with pytest.raises(calib.CalibError, match="model: 66 does not fit the nominal's architec"):
        calib.plan(nominal, 12, model=66)
    with pytest.raises(InputError, match="--tracker points: the PUS nominal plans"):
        calib.plan(nominal, 12, tracker="points")


def test_a_plan_for_another_machine_is_refused_by_evaluate(tmp_path: Path) -> None:
    nominal = _nominal("pus", tmp_path)
    plan = tmp_path / "plan.csv"
    code, _, err = _run(["--nominal", str(nominal), "--poses", "12", "--out", str(plan), *SMALL])
    assert code == 0, err
    other = tmp_path / "other.json"
    design = default_pus_design()
    write_chain_design(dataclasses.replace(design, rod_lengths=design.rod_lengths + 1e-3), other)
    code, out, err = _run(["--nominal", str(other), "--evaluate", str(plan), *SMALL])
    assert code == 2 and out == ""
    assert err.startswith(f"error: {plan}: the plan was made for another nominal design"), err
