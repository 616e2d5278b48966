"""Measurement CSV: bit-identical round trip and one-line errors naming line and column."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.errors import InputError
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.poses import (
    COLUMNS,
    Measurements,
    metadata_path,
    read_csv,
    to_csv_text,
    write_csv,
)


def sample(n: int = 8, seed: int = 80) -> Measurements:
    rng = np.random.default_rng(seed)
    p = rng.normal(0, 0.1, (n, 3)) + np.array([0.0, 0.0, 0.6])
    quat = matrix_to_quat(rotvec_to_matrix(rng.uniform(-0.1, 0.1, (n, 3))))
    return Measurements(p, quat, rng.uniform(0, 0.2, (n, 6)), {"seed": seed})


def test_round_trip_is_bit_identical(tmp_path: Path) -> None:
    m = sample()
    path = tmp_path / "m.csv"
    write_csv(m, path)
    back = read_csv(path)
    for name in ("positions", "quaternions", "encoders"):
        a, b = getattr(m, name), getattr(back, name)
        assert a.tobytes() == b.tobytes(), name
    assert back.metadata == {"seed": 80}
    assert json.loads(metadata_path(path).read_text()) == {"seed": 80}
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)


def test_extra_columns_any_order_and_empty_rows_at_the_end(tmp_path: Path) -> None:
    m = sample(3)
    cols = ["t", *reversed(COLUMNS)]
    rows = np.concatenate([m.positions, m.quaternions, m.encoders], axis=1)[:, ::-1]
    lines = [",".join(cols)] + [
        ",".join([str(k), *(repr(float(v)) for v in r)]) for k, r in enumerate(rows)
    ]
    path = tmp_path / "m.csv"
    # Spreadsheets end their exports with rows of separators; they hold nothing.
    path.write_text("\n".join([*lines, "", "," * len(COLUMNS), ""]) + "\n")
    back = read_csv(path)
    np.testing.assert_array_equal(back.encoders, m.encoders)
    np.testing.assert_array_equal(back.quaternions, m.quaternions)


def _with_line(lines: list[str], k: int, text: str) -> str:
    return "\n".join([*lines[:k], text, *lines[k:]]) + "\n"


def _good_lines() -> list[str]:
    return [
        ",".join(COLUMNS),
        "0,0,0.6,1,0,0,0,0.1,0.1,0.1,0.1,0.1,0.1",
        "0.01,0,0.6,1,0,0,0,0.1,0.1,0.1,0.1,0.1,0.12",
    ]


def _bad(lines: list[str], k: int, column: str, value: str) -> str:
    out = list(lines)
    cells = out[k].split(",")
    cells[COLUMNS.index(column)] = value
    out[k] = ",".join(cells)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file, expected a header"),
        ("\n", "empty file"),
        (",".join(COLUMNS) + "\n", "no measurement rows after the header"),
        (",".join(COLUMNS[:-1]) + "\n1,2\n", "line 1: missing column.s. q6"),
        (",".join([*COLUMNS, "x"]) + "\n", "line 1: duplicated column.s. x"),
        (_bad(_good_lines(), 2, "q3", "abc"), "line 3, column q3: not a number: 'abc'"),
        (_bad(_good_lines(), 1, "y", "nan"), "line 2, column y: non-finite value 'nan'"),
        (_bad(_good_lines(), 2, "q6", "inf"), "line 3, column q6: non-finite value 'inf'"),
        (_bad(_good_lines(), 2, "q6", ""), "line 3, column q6: empty cell"),
        # float() reads "0.08_5" as 0.085 and other scripts' digits as numbers: typos here.
        (_bad(_good_lines(), 2, "z", "0.6_1"), "line 3, column z: not a number: '0.6_1'"),
        (_bad(_good_lines(), 1, "q2", "\u0661"), "line 2, column q2: not a number"),
        (_bad(_good_lines(), 1, "x", "1e999"), "line 2, column x: '1e999' overflows"),
        # Rows are named by their file line, so no empty row may shift them.
        (_with_line(_good_lines(), 2, ""), "line 3: empty row between data rows"),
        (_with_line(_good_lines(), 2, "," * 12), "line 3: empty row between data rows"),
        (_bad(_good_lines(), 2, "qw", "1.1"), "line 3, columns qw..qz: quaternion norm 1.1"),
        ("\n".join([*_good_lines(), "1,2,3"]) + "\n", "line 4: 3 fields, the header has 13"),
    ],
)
def test_bad_csv_names_file_line_and_column(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "m.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        read_csv(path)
    assert str(info.value).startswith(str(path))
    assert "\n" not in str(info.value)


def test_good_lines_parse(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    path.write_text("\n".join(_good_lines()) + "\n")
    assert len(read_csv(path)) == 2


def test_measurements_validate_shapes_and_values() -> None:
    with pytest.raises(InputError, match=r"encoders: expected shape \(2, 6\)"):
        Measurements(np.zeros((2, 3)), np.ones((2, 4)), np.zeros((2, 5)))
    with pytest.raises(InputError, match="positions: non-finite value"):
        Measurements(np.full((1, 3), np.nan), np.ones((1, 4)), np.zeros((1, 6)))


def test_a_duplicated_json_key_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    write_csv(sample(2), path)
    metadata_path(path).write_text('{"noise": {"sigma_position": 1e-5, "sigma_position": 2e-5}}')
    with pytest.raises(InputError, match=r"invalid JSON .duplicate key 'sigma_position'"):
        read_csv(path)


def test_bad_metadata_sidecar(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    write_csv(sample(2), path)
    metadata_path(path).write_text("[1]")
    with pytest.raises(InputError, match="metadata must be a JSON object"):
        read_csv(path)


def test_a_byte_order_mark_is_accepted_in_json_as_in_csv(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    m = sample(3)
    path.write_text("\ufeff" + to_csv_text(m))
    metadata_path(path).write_text('\ufeff{"seed": 3}')
    back = read_csv(path)
    assert back.metadata == {"seed": 3}
    assert back.encoders.tobytes() == m.encoders.tobytes()
