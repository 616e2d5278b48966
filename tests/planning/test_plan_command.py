"""`python -m calib plan`: plans, tables, evaluation, and one-line errors (calib.cli.plan)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from calib.cli.plan import main
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.points import PointMeasurements, write_point_csv
from calib.observations.poses import COLUMNS, Measurements, read_csv, write_csv
from calib.planning.candidates import CandidateLimits, PoseBox, PoseSet, feasible, in_box

DESIGN = default_design()
TARGETS = np.array([[0.1, 0.0, 0.05], [-0.05, 0.087, 0.05], [-0.05, -0.087, 0.05]])  # [m]
# Small pools keep each command well under a second; the figures are not tested here.
FAST = ["--candidates", "400", "--random-sets", "40", "--validation", "50", "--restarts", "2"]


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(["plan", *argv], out, err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def nominal(tmp_path: Path) -> Path:
    path = tmp_path / "nominal.json"
    write_design(DESIGN, path)
    (tmp_path / "out").mkdir()
    return path


def test_plan_writes_a_valid_plan_csv(nominal: Path) -> None:
    out = nominal.parent / "out" / "plan.csv"
    code, stdout, stderr = run(
        ["--nominal", str(nominal), "--poses", "12", "--out", str(out), *FAST]
    )
    assert (code, stderr) == (0, "")
    header = out.read_text().splitlines()[0]
    assert header == ",".join(COLUMNS)
    plan = read_csv(out)
    assert len(plan) == 12
    poses = PoseSet(plan.positions, plan.rotations)
    # The default box: 0.4 of the 0.2 m stroke and 0.2 rad, about home.
    assert np.all(in_box(home_pose(DESIGN), PoseBox(0.08, 0.2), poses))
    assert np.all(feasible(DESIGN, poses, CandidateLimits()))
    # The leg commands are the nominal inverse kinematics of the poses (repr round trip;
    # quat_to_matrix renormalises, which moves q by ulps of the leg length).
    q = inverse_kinematics(DESIGN, plan.positions, plan.rotations)
    np.testing.assert_allclose(plan.encoders, q, rtol=0, atol=1e-14)
    meta = json.loads((out.parent / "plan.meta.json").read_text())["plan"]
    assert meta["seed"] == 0 and meta["poses"] == 12 and meta["criterion"] == "d"
    assert meta["trace"][0]["iteration"] == 0 and len(meta["trace"]) >= 2
    for text in ("param std", "pos std", "planned (D)", "random median (40 sets)"):
        assert text in stdout
    assert "12 poses, planned against the random median: rms parameter std" in stdout
    assert f"wrote {out}" in stdout


def test_several_sizes_print_a_table_and_write_one_plan_each(nominal: Path) -> None:
    out = nominal.parent / "out" / "plan.csv"
    argv = ["--nominal", str(nominal), "--poses", "8,12", "--out", str(out), *FAST]
    code, stdout, stderr = run([*argv, "--criterion", "a", "--model", "42"])
    assert (code, stderr) == (0, "")
    for k in (8, 12):
        assert len(read_csv(out.parent / f"plan.K{k}.csv")) == k
        assert f"{k:5d}  planned (A)" in stdout
        assert f"{k} poses, planned against the random median" in stdout
    assert not out.exists()


def test_evaluate_prints_observability_and_weak_directions(nominal: Path) -> None:
    out = nominal.parent / "out" / "plan.csv"
    assert run(["--nominal", str(nominal), "--poses", "10", "--out", str(out), *FAST])[0] == 0
    code, stdout, stderr = run(["--nominal", str(nominal), "--evaluate", str(out), *FAST])
    assert (code, stderr) == (0, "")
    assert f"evaluate {out}: 10 poses (encoders ignored)" in stdout
    for name, source in (
        ("O1", "Borm & Menq 1991"),
        ("O2", "Driels & Pathre 1990"),
        ("O3", "Nahvi, Hollerbach & Hayward 1994"),
        ("O4", "Nahvi & Hollerbach 1996"),
        ("O5", "Sun & Hollerbach 2008"),
    ):
        line = next(x for x in stdout.splitlines() if x.strip().startswith(f"{name} = "))
        assert source in line and float(line.split("=")[1].split()[0]) > 0
    assert "condition number s_1 / s_m = " in stdout
    lines = stdout.splitlines()
    k = lines.index(next(x for x in lines if x.startswith("weakest parameter directions")))
    assert [x.strip()[:2] for x in lines[k + 1 : k + 4]] == ["1.", "2.", "3."]
    assert all(" um  " in x for x in lines[k + 1 : k + 4])
    assert "this set" in stdout and "random best 5 %" in stdout


def test_evaluate_registers_tracker_frame_measurements(nominal: Path, tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    p0, R0 = home_pose(DESIGN)
    p = p0 + rng.uniform(-0.04, 0.04, (25, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (25, 3))) @ R0
    frames = Frames(
        Transform(np.array([2.0, -1.0, 0.3]), rotvec_to_matrix(np.array([0.2, -2.5, 0.4]))),
        Transform(np.array([0.02, 0.01, 0.05]), np.eye(3)),
    )
    p_t, R_t = platform_in_tracker(frames, p, R)
    m = Measurements(p_t, matrix_to_quat(R_t), inverse_kinematics(DESIGN, p, R))
    write_csv(m, tmp_path / "cal.csv")
    argv = ["--nominal", str(nominal), "--evaluate", str(tmp_path / "cal.csv"), *FAST]
    code, stdout, stderr = run([*argv, "--frame", "tracker", "--poses-frame", "tracker"])
    assert (code, stderr) == (0, "")
    assert "25 poses (encoders ignored, frames registered from its encoders)" in stdout
    # Registered to noise-free data, the platform poses are the true ones: all in the box,
    # and as many outside the stroke margins as the true poses.
    outside = int(np.sum(~feasible(DESIGN, PoseSet(p, R), CandidateLimits())))
    if outside:
        assert f"note: 0 of 25 poses lie outside the box, {outside} outside" in stdout
    else:
        assert "note:" not in stdout
    assert "observability of the whitened identification Jacobian (150 x 36" in stdout


def test_help_defines_the_indices_and_the_conditioning_limit() -> None:
    code, stdout, _ = run(["--help"])
    assert code == 0
    for text in ("O1 = (s_1 s_2 ... s_m)^(1/m) / sqrt(n)", "O5 = 1 / sum_i 1/s_i^2"):
        assert text in stdout
    assert "--max-condition C" in stdout and "(default 100)" in stdout


BAD: list[tuple[list[str], str]] = [
    (["--poses", "12"], "--poses: needs --out"),
    (["--poses", "12", "--out", "OUT", "--evaluate", "NOM"], "not both or none"),
    ([], "give either --poses"),
    (["--poses", "12", "--out", "OUT", "--tracker", "points"], "no field targets"),
    (
        ["--poses", "12", "--out", "OUT", "--tracker", "points", "--noise-rot", "1e-5"],
        "--noise-rot",
    ),
    (["--poses", "0", "--out", "OUT"], "pose counts must be >= 1"),
    (["--poses", "12,12", "--out", "OUT"], "repeat"),
    (["--poses", "x", "--out", "OUT"], "expected K or K1,K2"),
    (["--poses", "12", "--out", "OUT", "--rotation", "2"], "must be below"),
    (["--poses", "12", "--out", "OUT", "--stroke-margin", "0.6"], "fraction in [0, 0.5)"),
    (["--poses", "12", "--out", "OUT", "--noise-pos", "-1"], "--noise-pos"),
    (["--poses", "12", "--out", "OUT", "--noise-pos", "0", "--noise-rot", "0"], "cannot weight"),
    (["--poses", "5", "--out", "OUT"], "plan at least 6 poses"),
    (["--poses", "12", "--out", "OUT", "--translation", "0.5"], "reduce --translation"),
    (["--poses", "300", "--out", "OUT"], "exceed the 200 uniform candidates"),
    (["--poses", "12", "--out", "MISSING/plan.csv"], "does not exist"),
    (["--poses", "12", "--out", "NOM"], "the --nominal input"),
    (["--poses", "12", "--out", "DIR"], "is a directory"),
    (["--evaluate", "NOM", "--out", "OUT"], "--evaluate writes no file"),
    (["--evaluate", "BAD"], "line 3, column q2"),
    (["--evaluate", "OUT", "--poses-frame", "tracker"], "only with --evaluate and --frame tracker"),
]


@pytest.mark.parametrize(("argv", "message"), BAD, ids=[m for _, m in BAD])
def test_bad_input_is_one_error_line_and_no_output(
    nominal: Path, argv: list[str], message: str
) -> None:
    folder = nominal.parent
    bad = folder / "bad.csv"
    bad.write_text(
        ",".join(COLUMNS)
        + "\n"
        + ",".join(["0"] * 3 + ["1"] + ["0"] * 9)
        + "\n"
        + ",".join(["0"] * 3 + ["1"] + ["0"] * 4 + ["x"] + ["0"] * 4)
        + "\n"
    )
    names = {
        "OUT": str(folder / "out" / "plan.csv"),
        "NOM": str(nominal),
        "BAD": str(bad),
        "MISSING/plan.csv": str(folder / "missing" / "plan.csv"),
        "DIR": str(folder / "out"),
    }
    args = [names.get(a, a) for a in argv]
    code, stdout, stderr = run(["--nominal", str(nominal), *args, *FAST])
    assert code == 2
    assert stderr.startswith("error: ") and stderr.count("\n") == 1 and message in stderr
    assert "wrote" not in stdout
    assert list((folder / "out").iterdir()) == []


def test_point_tracker_plans_and_evaluates_point_files(tmp_path: Path) -> None:
    nominal = tmp_path / "nominal.json"
    write_design(DESIGN, nominal)
    data = json.loads(nominal.read_text())
    data["targets"] = TARGETS.tolist()
    nominal.write_text(json.dumps(data))
    out = tmp_path / "plan.csv"
    argv = ["--nominal", str(nominal), "--tracker", "points", "--frame", "tracker", *FAST]
    code, stdout, stderr = run([*argv, "--poses", "12", "--out", str(out)])
    assert (code, stderr) == (0, "")
    assert "point tracker (3 targets)" in stdout and "noise: point sigma 10 um" in stdout
    plan = read_csv(out)
    # A point tracker measuring the planned poses (its file has no poses: only points).
    y = np.einsum("nab,kb->nka", plan.rotations, TARGETS) + plan.positions[:, None, :]
    write_point_csv(PointMeasurements(y, plan.encoders), tmp_path / "points.csv")
    code, stdout, stderr = run([*argv, "--evaluate", str(tmp_path / "points.csv")])
    assert (code, stderr) == (0, "")
    assert "12 poses (poses from the nominal forward kinematics of its encoders)" in stdout
    # 3 coordinates of 3 targets per pose; theta (36) + tracker (6) + targets (9) - gauge (12).
    assert "Jacobian (108 x 39;" in stdout
    assert "note:" not in stdout  # FK of the nominal commands gives back the planned poses


def test_tracker_frame_poses_read_as_base_poses_are_refused_with_a_hint(
    nominal: Path, tmp_path: Path
) -> None:
    rng = np.random.default_rng(10)
    p0, R0 = home_pose(DESIGN)
    p = p0 + rng.uniform(-0.04, 0.04, (20, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (20, 3))) @ R0
    p_t = p + np.array([3.0, 0.0, 0.0])  # a tracker 3 m away: every pose far outside the box
    write_csv(
        Measurements(p_t, matrix_to_quat(R), inverse_kinematics(DESIGN, p, R)), tmp_path / "t.csv"
    )
    code, stdout, stderr = run(
        ["--nominal", str(nominal), "--evaluate", str(tmp_path / "t.csv"), *FAST]
    )
    # As identify: the encoders say the poses are not base-frame poses of this design.
    assert (code, stdout) == (2, "") and stderr.count("\n") == 1
    assert f"{tmp_path / 't.csv'}: line 2" in stderr
    assert "poses in the tracker's frame (--frame tracker --poses-frame tracker)?" in stderr


def test_a_nominal_without_stroke_needs_the_box(tmp_path: Path) -> None:
    path = tmp_path / "free.json"
    write_design(DESIGN.with_stroke(None), path)
    code, _, stderr = run(
        ["--nominal", str(path), "--poses", "8", "--out", str(tmp_path / "p.csv")]
    )
    assert code == 2 and stderr == f"error: {path}: no stroke; give the box with --translation\n"
    assert not (tmp_path / "p.csv").exists()


def test_a_missing_nominal_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "none.json"
    code, _, stderr = run(["--nominal", str(missing), "--evaluate", str(missing)])
    assert code == 2 and str(missing) in stderr and stderr.count("\n") == 1


def test_the_gain_line_says_larger_when_the_set_is_worse() -> None:
    from calib.planning.report import _ratio

    assert _ratio(3.0, 1.5) == "2x smaller"
    assert _ratio(1.0, 1.5) == "1.5x larger"
    assert _ratio(float("nan"), 1.0) == "n/a"
