"""`python -m calib identify`: a good run, and every bad input giving one line and exit 2."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.files.design_json import design_to_dict, read_design, write_design
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import COLUMNS, Measurements, write_csv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def files(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A nominal JSON, noise-free measurements of a perturbed machine, and the output path."""
    rng = np.random.default_rng(90)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(42) + rng.normal(0, 3e-4, 42))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (40, 3))
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (40, 3))) @ R0
    m = Measurements(p, matrix_to_quat(R), inverse_kinematics(truth, p, R))
    write_design(nominal, tmp_path / "nominal.json")
    write_csv(m, tmp_path / "m.csv")
    (tmp_path / "truth.json").write_text(json.dumps(design_to_dict(truth)))
    (tmp_path / "out").mkdir()
    return tmp_path / "nominal.json", tmp_path / "m.csv", tmp_path / "out" / "r.json"


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(argv, out, err)
    return code, out.getvalue(), err.getvalue()


def args(nominal: Path, meas: Path, out: Path, *extra: str) -> list[str]:
    base = ["identify", "--nominal", str(nominal), "--measurements", str(meas), "--out", str(out)]
    return [*base, *extra]


def test_identify_writes_the_result_json(files: tuple[Path, Path, Path]) -> None:
    nominal, meas, out = files
    code, stdout, stderr = run(args(nominal, meas, out, "--model", "42"))
    assert (code, stderr) == (0, "")
    result = json.loads(out.read_text())
    for key in (
        "base_joints",
        "platform_joints",
        "leg_offsets",
        "stroke",
        "model",
        "method",
        "iterations",
        "residual_rms",
        "parameter_std",
        "condition_number",
    ):
        assert key in result, key
    assert result["model"] == 42 and len(result["parameter_std"]) == 42
    truth = json.loads((nominal.parent / "truth.json").read_text())
    # Noise-free data: the 42 parameters come back to round-off (see test_identify).
    np.testing.assert_allclose(result["base_joints"], truth["base_joints"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(result["leg_offsets"], truth["leg_offsets"], rtol=0, atol=1e-12)
    assert f"{result['iterations']} iterations" in stdout
    assert "residual RMS" in stdout and " um" in stdout and "condition number" in stdout
    assert "status converged" in stdout and f"wrote {out}" in stdout


def test_entry_point_runs_as_a_module(files: tuple[Path, Path, Path]) -> None:
    nominal, meas, out = files
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-m", "calib", *args(nominal, meas, out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["model"] == 36
    bad = subprocess.run(
        [sys.executable, "-m", "calib", *args(nominal, nominal, out.with_name("x.json"))],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        check=False,
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith(f"error: {nominal}")
    assert not out.with_name("x.json").exists()


def _csv_with(meas: Path, column: str, value: str, line: int = 3) -> None:
    lines = meas.read_text().splitlines()
    cells = lines[line - 1].split(",")
    cells[COLUMNS.index(column)] = value
    lines[line - 1] = ",".join(cells)
    meas.write_text("\n".join(lines) + "\n")


def _json_with(nominal: Path, **over: object) -> None:
    data = json.loads(nominal.read_text())
    data.update(over)
    nominal.write_text(json.dumps(data))


def _drop_column(meas: Path) -> None:
    lines = [",".join(line.split(",")[:-1]) for line in meas.read_text().splitlines()]
    meas.write_text("\n".join(lines) + "\n")


Spoil = Callable[[Path, Path], object]

CASES: dict[str, tuple[Spoil, str]] = {
    "missing column": (lambda n, m: _drop_column(m), "m.csv: line 1: missing column(s) q6"),
    "non-numeric": (lambda n, m: _csv_with(m, "q2", "1.2.3"), "m.csv: line 3, column q2: not a"),
    "quaternion": (lambda n, m: _csv_with(m, "qx", "0.3"), "m.csv: line 3, columns qw..qz"),
    "nan": (lambda n, m: _csv_with(m, "z", "NaN", 5), "m.csv: line 5, column z: non-finite"),
    "infinity": (lambda n, m: _csv_with(m, "q1", "-inf"), "m.csv: line 3, column q1: non-fin"),
    "empty csv": (lambda n, m: m.write_text(""), "m.csv: empty file"),
    "empty json": (lambda n, m: n.write_text(""), "nominal.json: empty file"),
    "joints": (
        lambda n, m: _json_with(n, base_joints=[[0, 0, 0]] * 5),
        "nominal.json: field base_joints: expected 6 joints, got 5",
    ),
    "json nan": (
        lambda n, m: n.write_text(n.read_text().replace("0.5", "NaN", 1)),
        "nominal.json: invalid JSON (non-finite number NaN",
    ),
    "units": (
        lambda n, m: _json_with(n, leg_offsets=[600.0] * 6),
        "m.csv: line 2, column q1: leg length",
    ),
    "too few poses": (
        lambda n, m: m.write_text("\n".join(m.read_text().splitlines()[:5]) + "\n"),
        "4 distinct pose(s) (4 rows) cannot identify 6 parameters",
    ),
    "missing file": (lambda n, m: m.unlink(), "m.csv: cannot read"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_one_line_exit_2_and_no_output(
    files: tuple[Path, Path, Path], case: str
) -> None:
    nominal, meas, out = files
    spoil, message = CASES[case]
    spoil(nominal, meas)
    code, stdout, stderr = run(args(nominal, meas, out))
    assert code == 2
    assert stderr.startswith("error: ") and stderr.count("\n") == 1, stderr
    assert message in stderr, stderr
    assert stdout == ""
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())  # no temporary either


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "required: command"),
        (["identify", "--nominal", "n.json"], "required: --measurements, --out"),
        (
            ["identify", "--nominal", "n", "--measurements", "m", "--out", "o", "--model", "40"],
            "--model: invalid choice: 40",
        ),
        (
            ["identify", "--nominal", "n", "--measurements", "m", "--out", "o", "--method", "x"],
            "--method: invalid choice: 'x'",
        ),
    ],
)
def test_usage_errors_exit_2_with_one_line(argv: list[str], message: str) -> None:
    code, stdout, stderr = run(argv)
    assert code == 2 and stdout == ""
    assert stderr.count("\n") == 1 and stderr.startswith("error: python -m calib")
    assert message in stderr


def test_as_many_poses_as_parameters_writes_null_std_and_says_why(
    files: tuple[Path, Path, Path],
) -> None:
    nominal, meas, out = files
    meas.write_text("\n".join(meas.read_text().splitlines()[:7]) + "\n")  # header + 6 poses
    code, _, stderr = run(args(nominal, meas, out, "--method", "paper"))
    assert code == 0
    assert stderr.startswith("warning: 6 poses for 6 parameters per chain leave the residuals no")
    assert stderr.count("\n") == 1
    text = out.read_text()
    assert "NaN" not in text  # strict JSON: an unknown std is null, never a bare NaN
    result = json.loads(text)
    assert result["parameter_std"] == [None] * 36
    assert any("parameter_std unknown" in note for note in result["notes"])


def test_output_into_a_missing_folder_is_refused_and_creates_nothing(
    files: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    nominal, meas, _ = files
    target = tmp_path / "typo" / "deeper" / "r.json"
    code, stdout, stderr = run(args(nominal, meas, target))
    assert code == 2 and stdout == "" and stderr.count("\n") == 1
    assert f"folder {target.parent} does not exist" in stderr
    assert not (tmp_path / "typo").exists()


def test_result_file_has_ordinary_permissions(files: tuple[Path, Path, Path]) -> None:
    nominal, meas, out = files
    assert run(args(nominal, meas, out))[0] == 0
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_a_result_reads_back_as_the_next_nominal(files: tuple[Path, Path, Path]) -> None:
    nominal, meas, out = files
    assert run(args(nominal, meas, out, "--model", "42"))[0] == 0
    identified = read_design(out)  # every result field is known to the geometry reader
    truth = read_design(nominal.parent / "truth.json")
    assert identified.allclose(truth, atol=1e-12)
    code, _, stderr = run(args(out, meas, out.with_name("again.json"), "--model", "42"))
    assert (code, stderr) == (0, "")


def test_an_unknown_geometry_field_is_named(files: tuple[Path, Path, Path]) -> None:
    nominal, meas, out = files
    data = json.loads(nominal.read_text())
    data["strok"] = data.pop("stroke")
    nominal.write_text(json.dumps(data))
    code, _, stderr = run(args(nominal, meas, out))
    assert code == 2 and stderr.count("\n") == 1
    assert "unknown field(s) strok (a typo?" in stderr and not out.exists()


@pytest.mark.parametrize("method", ["paper", "gls", "gls-robust"])
def test_the_result_names_the_method_as_the_option_does(
    files: tuple[Path, Path, Path], method: str
) -> None:
    nominal, meas, out = files
    code, stdout, _ = run(args(nominal, meas, out, "--method", method))
    assert code == 0 and f"({method})" in stdout
    assert json.loads(out.read_text())["method"] == method


def test_estimated_noise_is_not_reported_as_a_passed_test(tmp_path: Path) -> None:
    rng = np.random.default_rng(91)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0, 3e-4, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (60, 3))
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (60, 3))) @ R0
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), PoseNoise(1e-5, 5e-5), rng)
    write_design(nominal, tmp_path / "n.json")
    write_csv(Measurements(m.positions, m.quaternions, m.encoders), tmp_path / "m.csv")
    code, stdout, _ = run(
        args(tmp_path / "n.json", tmp_path / "m.csv", tmp_path / "r.json", "--noise", "estimate")
    )
    assert code == 0
    assert "model adequacy: not tested (the noise was estimated" in stdout
    assert "passed at alpha" not in stdout
    notes = json.loads((tmp_path / "r.json").read_text())["notes"]
    assert any(n.endswith("the per-leg trend test checks the model instead") for n in notes)
