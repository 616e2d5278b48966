"""Inputs that were used silently or blamed on the wrong thing: repeated rows in held-out
data, one pose measured again and again, poses in millimetres scored as a plan, a sweep
workspace rotation beyond what a rotation vector can name."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from bench.cli import build_parser
from tests.cli_driver import one_error_line, run, snapshot, write_campaign

REPEATED = "row(s) repeat another exactly (lines"


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    write_campaign(tmp_path)
    return tmp_path


def _rows(folder: Path) -> list[str]:
    return (folder / "m.csv").read_text().splitlines()


def _write(folder: Path, name: str, lines: list[str]) -> Path:
    path = folder / f"{name}.csv"
    path.write_text("\n".join(lines) + "\n")
    (folder / f"{name}.meta.json").write_text((folder / "m.meta.json").read_text())
    return path


@pytest.mark.parametrize("command", ["validate", "register"])
def test_repeated_held_out_rows_are_warned_of_as_identify_does(folder: Path, command: str) -> None:
    lines = _rows(folder)
    path = _write(folder, "dup", [*lines, lines[3]])  # data row 3 again, as line 32
    argv = ["calib", command, "--geometry", str(folder / "g.json"), "--measurements", str(path)]
    code, _, err = run([*argv, "--out", str(folder / "o.json")])
    assert code == 0, err
    assert f"warning: 1 {REPEATED} 32 = 4)" in err
    report = json.loads((folder / "o.json").read_text())
    warnings = report["warnings"] if command == "validate" else report["registration"]["warnings"]
    assert any(REPEATED in w for w in warnings)
    # Without a repeat: no such line (the warning is about the rows, not always there).
    code, _, err = run([*argv[:-1], str(folder / "m.csv"), "--out", str(folder / "o.json")])
    assert code == 0 and REPEATED not in err


@pytest.mark.parametrize("command", ["register", "validate-tracker", "identify-tracker"])
def test_one_pose_repeated_is_named_not_the_noise_figure(folder: Path, command: str) -> None:
    lines = _rows(folder)
    path = _write(folder, "rep", [lines[0]] + [lines[1]] * 20)
    name, _, frame = command.partition("-")
    key = "--nominal" if name == "identify" else "--geometry"
    source = "n.json" if name == "identify" else "g.json"
    argv = ["calib", name, key, str(folder / source), "--measurements", str(path)]
    argv += ["--frame", "tracker"] if frame else []
    argv += [] if command == "validate-tracker" else ["--out", str(folder / "o.json")]
    before = snapshot(folder)
    code, out, err = run(argv)
    one_error_line(code, out, err, f"{path}: ")
    assert "spread" not in err and "meta.json" not in err  # not the sidecar's noise
    assert ("1 distinct pose(s) (20 rows)" if name == "identify" else "repeat them exactly") in err
    assert snapshot(folder) == before


def test_a_pose_repeated_among_others_registers_with_a_warning(folder: Path) -> None:
    # The copies' zero relative rotations used to make the hand-eye misfit infinite.
    lines = _rows(folder)
    path = _write(folder, "rep", [lines[0]] + [lines[1]] * 20 + lines[2:12])
    argv = ["calib", "register", "--geometry", str(folder / "g.json"), "--measurements"]
    code, _, err = run([*argv, str(path), "--out", str(folder / "o.json")])
    assert code == 0, err
    assert f"warning: 19 {REPEATED}" in err and "misfit" not in err


def test_plan_evaluate_names_positions_in_millimetres(folder: Path) -> None:
    lines = _rows(folder)
    mm = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        mm.append(",".join([repr(float(c) * 1e3) for c in cells[:3]] + cells[3:]))
    path = _write(folder, "mm", mm)
    before = snapshot(folder)
    argv = ["calib", "plan", "--nominal", str(folder / "n.json"), "--evaluate", str(path)]
    one_error_line(*run(argv), f"{path}: line 2, column q1", "wrong units")
    # identify names the same file the same way
    argv = ["calib", "identify", "--nominal", str(folder / "n.json"), "--measurements", str(path)]
    one_error_line(*run([*argv, "--out", str(folder / "o.json")]), "line 2, column q1")
    assert snapshot(folder) == before


@pytest.mark.parametrize("rotation", ["10", "1.8138", "3.1416"])
def test_a_sweep_rotation_beyond_the_planners_limit_is_refused(
    tmp_path: Path, rotation: str
) -> None:
    out = tmp_path / "s"
    argv = ["bench", "sweep", "--out", str(out), "--noise-pos", "1e-5", "--rotation", rotation]
    code, stdout, err = run(argv)
    assert code == 2 and stdout == "" and err.count("\n") == 1
    assert f"argument --rotation: must be below 1.8138 rad (pi/sqrt(3)), got {rotation}" in err
    assert not out.exists()
    parser = build_parser(io.StringIO(), io.StringIO())
    args = parser.parse_args(
        ["sweep", "--out", str(out), "--noise-pos", "1e-5", "--rotation", "1.8"]
    )
    assert args.rotation == 1.8  # just below the limit: the planner's rule, not a stricter one
