"""One numbering for rows in every message: the row's line in the CSV file.

A gross encoder value (a blunder) in one row is named by that row's line by plain GLS
(which only warns), by the robust method (which rejects it) and by the cell reader (a
bad cell in the same row), so the user finds the same line whatever reported it.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import COLUMNS

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)
BLUNDER_ROW = 9  # 0-based data row; its line in the file is 11 (the header is line 1)


def _write(tmp_path: Path, blunder: float) -> tuple[Path, Path]:
    rng = np.random.default_rng(1311)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (50, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (50, 3))) @ R0
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), NOISE, rng)
    rows = np.concatenate([m.positions, m.quaternions, m.encoders], axis=1)
    rows[BLUNDER_ROW, COLUMNS.index("q1")] += blunder  # [m]: 5000 sigma of the encoder
    lines = [",".join(COLUMNS), *(",".join(repr(float(v)) for v in r) for r in rows)]
    csv = tmp_path / "m.csv"
    csv.write_text("\n".join(lines) + "\n")
    (tmp_path / "m.meta.json").write_text(
        '{"noise": {"sigma_position": 1e-5, "sigma_rotation": 5e-5, "sigma_encoder": 1e-6}}'
    )
    write_design(nominal, tmp_path / "nominal.json")
    return tmp_path / "nominal.json", csv


def _identify(nominal: Path, csv: Path, *extra: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    argv = ["identify", "--nominal", str(nominal), "--measurements", str(csv)]
    code = main([*argv, "--out", str(csv.with_name("r.json")), *extra], out, err)
    return code, out.getvalue(), err.getvalue()


def test_a_blunder_is_named_by_its_file_line_by_every_method(tmp_path: Path) -> None:
    nominal, csv = _write(tmp_path, 5e-3)
    line = BLUNDER_ROW + 2
    code, _, err = _identify(nominal, csv)
    assert code == 0
    assert f"the largest pose residual is at line {line}," in err
    code, out, _ = _identify(nominal, csv, "--method", "gls-robust")
    assert code == 0
    assert f"outlier poses rejected (their file lines): {line}\n" in out


def test_a_clean_fit_names_no_pose(tmp_path: Path) -> None:
    nominal, csv = _write(tmp_path, 0.0)
    code, _, err = _identify(nominal, csv)
    assert (code, err) == (0, "")


@pytest.mark.parametrize("cell", ["0.1_5", "", "\u0661"])
def test_a_bad_cell_in_the_same_row_names_the_same_line(tmp_path: Path, cell: str) -> None:
    nominal, csv = _write(tmp_path, 0.0)
    lines = csv.read_text().splitlines()
    cells = lines[BLUNDER_ROW + 1].split(",")
    cells[COLUMNS.index("q1")] = cell
    lines[BLUNDER_ROW + 1] = ",".join(cells)
    csv.write_text("\n".join(lines) + "\n")
    code, _, err = _identify(nominal, csv)
    assert code == 2
    assert err.startswith(f"error: {csv}: line {BLUNDER_ROW + 2}, column q1: ")
    assert err.count("\n") == 1


def test_a_fit_that_fails_on_a_blunder_names_its_line(tmp_path: Path) -> None:
    nominal, csv = _write(tmp_path, 0.09)  # 9 cm on one encoder: the fit runs away
    code, out, err = _identify(nominal, csv, "--model", "42")
    assert code != 0 and out == ""
    assert err.startswith(f"error: {csv}: ") and err.count("\n") == 1
    assert f"the largest pose residual is at line {BLUNDER_ROW + 2}," in err
    assert "stand out at the nominal design" in err and "check that row" in err
    # gls-robust starts from the same fit and fails alike: it is not what to try.
    assert "--method gls-robust" not in err
    assert "no result written" in err and not csv.with_name("r.json").exists()


def test_repeated_rows_are_named_by_their_lines(tmp_path: Path) -> None:
    nominal, csv = _write(tmp_path, 0.0)
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([*lines, lines[2], lines[6]]) + "\n")  # data rows 1 and 5 again
    code, _, err = _identify(nominal, csv)
    assert code == 0
    assert "2 row(s) repeat another exactly (lines 52 = 3, 53 = 7)" in err
