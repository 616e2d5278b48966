"""The term covariates a measurement CSV may carry (DESIGN.md, "Non-geometric terms").

Optional columns next to the pose and encoder columns: `temp` (one sensor for all legs)
or `temp1..temp6` [deg C], `dir1..dir6` (+1 the leg last moved outward, -1 inward) and
`mass` [kg] (the payload at the pose). A file without any of them has no covariates.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.files.textfile import csv_line, data_rows, parse_cell
from calib.mechanism.design import N_LEGS
from calib.mechanism.terms import Covariates

TEMPERATURE_LEGS = tuple(f"temp{i}" for i in range(1, N_LEGS + 1))
DIRECTIONS = tuple(f"dir{i}" for i in range(1, N_LEGS + 1))
COVARIATE_COLUMNS = ("temp", *TEMPERATURE_LEGS, *DIRECTIONS, "mass")


def header_of(text: str) -> list[str]:
    """The column names of a CSV text's first line (a byte-order mark stripped)."""
    end = text.find("\n")
    first = text if end < 0 else text[:end]
    return [c.strip().lstrip("\ufeff").strip() for c in next(csv.reader([first]), [])]


def covariates_from_text(path: Path, text: str, clean: bool = False) -> Covariates | None:
    """The covariate columns of a measurement CSV's text, or None when it has none.

    `clean`: the file passed the pose reader's fast checks (plain numbers, no blank or
    short rows), so numpy's parser reads the columns (memory: the columns, not the cells).
    Errors name the file, line and column (a missing leg of `temp1..6` or `dir1..6`, a
    direction other than +1 or -1, a negative mass, a non-number).
    """
    header = header_of(text)
    present = [c for c in COVARIATE_COLUMNS if c in header]
    if not present:
        return None
    table = None
    if clean and all(header.count(c) == 1 for c in present):
        where = [header.index(c) for c in present]
        raw = np.loadtxt(path, delimiter=",", skiprows=1, usecols=where, ndmin=2)
        table = {c: raw[:, k] for k, c in enumerate(present)}
    body = [] if table is not None else data_rows(path, list(csv.reader(io.StringIO(text))))

    def column(name: str) -> np.ndarray:
        if table is not None:
            return table[name]
        k = header.index(name)
        return np.array([parse_cell(path, line, name, row[k].strip()) for line, row in body])

    def line_of(row: int) -> int:
        return csv_line(row) if table is not None else body[row][0]

    temperature, columns = None, "temp"
    legs = [c for c in TEMPERATURE_LEGS if c in header]
    if "temp" in header and legs:
        raise InputError(f"{path}: line 1: give temp or temp1..temp6, not both")
    if legs:
        missing = [c for c in TEMPERATURE_LEGS if c not in header]
        if missing:
            raise InputError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        temperature, columns = np.stack([column(c) for c in TEMPERATURE_LEGS], 1), "temp1..6"
    elif "temp" in header:
        temperature = np.repeat(column("temp")[:, None], N_LEGS, 1)
    direction = None
    dirs = [c for c in DIRECTIONS if c in header]
    if dirs:
        missing = [c for c in DIRECTIONS if c not in header]
        if missing:
            raise InputError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
        direction = np.stack([column(c) for c in DIRECTIONS], 1)
        bad = np.argwhere((direction != 1.0) & (direction != -1.0))
        if bad.size:
            r, i = int(bad[0, 0]), int(bad[0, 1])
            raise InputError(
                f"{path}: line {line_of(r)}, column dir{i + 1}: expected +1 (outward) or -1 "
                f"(inward), got {direction[r, i]:g}"
            )
    mass = None
    if "mass" in header:
        mass = column("mass")
        neg = np.flatnonzero(mass < 0)
        if neg.size:
            raise InputError(
                f"{path}: line {line_of(int(neg[0]))}, column mass: negative mass "
                f"{mass[neg[0]]:g} kg"
            )
    return Covariates(temperature, direction, mass, columns)


def covariate_table(covariates: Covariates) -> tuple[tuple[str, ...], np.ndarray]:
    """The CSV column names and values (n, k) of `covariates` (the reader's inverse)."""
    names: list[str] = []
    cols: list[np.ndarray] = []
    if covariates.temperature is not None:
        T = covariates.temperature
        if covariates.temperature_columns == "temp":
            names.append("temp")
            cols.append(T[:, :1])
        else:
            names += TEMPERATURE_LEGS
            cols.append(T)
    if covariates.direction is not None:
        names += DIRECTIONS
        cols.append(covariates.direction)
    if covariates.mass is not None:
        names.append("mass")
        cols.append(covariates.mass[:, None])
    return tuple(names), np.concatenate(cols, 1)
