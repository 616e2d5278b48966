"""Measurements: tracked platform poses and encoder readings, and their CSV file.

CSV (DESIGN.md), one row per pose, header required, extra columns allowed:

    x,y,z,qw,qx,qy,qz,q1,q2,q3,q4,q5,q6

Metadata (seeds, tracker and encoder configuration) travels in a sidecar JSON file
`<name>.meta.json` so the CSV itself stays plain for external tools.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError, SidecarError
from calib.files.atomic import atomic_write_text
from calib.files.textfile import (
    csv_line,
    data_rows,
    exists,
    parse_cell,
    plain_number_text,
    read_json,
    read_table_text,
)
from calib.mechanism.rotations import quat_to_matrix
from calib.mechanism.terms import Covariates
from calib.observations.covariates import covariate_table, covariates_from_text

Array = NDArray[np.float64]
COLUMNS: tuple[str, ...] = (
    "x", "y", "z", "qw", "qx", "qy", "qz", "q1", "q2", "q3", "q4", "q5", "q6",
)  # fmt: skip
# A tracker's quaternion is unit to its print precision; beyond this it is not a rotation.
QUAT_NORM_TOLERANCE = 1e-3


@dataclass(frozen=True, eq=False)
class Measurements:
    """One measurement set.

    Attributes:
        positions: (n, 3) platform origin in the base frame [m].
        quaternions: (n, 4) unit wxyz orientation of the platform in the base frame.
        encoders: (n, 6) drive displacements read by the encoders [m].
        metadata: seeds, configurations and provenance (JSON-serialisable).
        covariates: the term covariates recorded with the poses (temperature, approach
            direction, payload), or None (calib.mechanism.terms).
    """

    positions: Array
    quaternions: Array
    encoders: Array
    metadata: Mapping[str, Any] = field(default_factory=dict)
    covariates: Covariates | None = None

    def __post_init__(self) -> None:
        p = np.array(self.positions, dtype=float)
        qt = np.array(self.quaternions, dtype=float)
        e = np.array(self.encoders, dtype=float)
        n = p.shape[0] if p.ndim == 2 else -1
        for name, arr, width in (("positions", p, 3), ("quaternions", qt, 4), ("encoders", e, 6)):
            if arr.shape != (n, width):
                raise InputError(
                    f"measurements {name}: expected shape ({n}, {width}), got {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise InputError(f"measurements {name}: non-finite value")
            arr.setflags(write=False)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "quaternions", qt)
        object.__setattr__(self, "encoders", e)
        object.__setattr__(self, "metadata", dict(self.metadata))
        if self.covariates is not None:
            for name, arr in vars(self.covariates).items():
                if isinstance(arr, np.ndarray) and arr.shape[0] != n:
                    raise InputError(
                        f"measurements covariates {name}: {arr.shape[0]} rows, not {n}"
                    )

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @functools.cached_property
    def rotations(self) -> Array:
        """(n, 3, 3) rotation matrices of the measured orientations (computed once, read-only:
        every estimator iteration reads them)."""
        R = quat_to_matrix(self.quaternions)
        R.setflags(write=False)
        return R

    def evenly_spaced(self, most: int) -> Measurements:
        """These measurements, or `most` of their rows evenly spread over the file."""
        if len(self) <= most:
            return self
        return self.subset(np.linspace(0, len(self) - 1, most).round().astype(np.intp))

    def data_rows(self) -> Array:
        """(n, 13) the file's numbers per row: position, quaternion, encoders."""
        out: Array = np.concatenate([self.positions, self.quaternions, self.encoders], 1)
        return out

    def subset(self, rows: ArrayLike) -> Measurements:
        """The measurements at the given row indices (or boolean mask)."""
        idx = np.asarray(rows)
        cov = None if self.covariates is None else self.covariates.subset(idx)
        return Measurements(
            self.positions[idx], self.quaternions[idx], self.encoders[idx], self.metadata, cov
        )


def metadata_path(csv_path: str | Path) -> Path:
    """The sidecar metadata file of a measurement CSV: `M.csv` -> `M.meta.json`."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".meta.json")


def rows_csv_text(header: Sequence[str], rows: Array) -> str:
    """The CSV text of a header and rows (n, k) (repr precision: a write-read round trip is
    bit-identical). Pose and point files alike."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([repr(float(v)) for v in row])
    return buf.getvalue()


def write_campaign(path: str | Path, text: str, metadata: Mapping[str, Any]) -> None:
    """Write a campaign's CSV text and, when there is metadata, its sidecar JSON; both
    atomically."""
    atomic_write_text(path, text)
    if metadata:
        atomic_write_text(metadata_path(path), json.dumps(metadata, indent=2) + "\n")


def to_csv_text(m: Measurements) -> str:
    """The CSV text of `m` (repr precision: a write-read round trip is bit-identical)."""
    data = np.concatenate([m.positions, m.quaternions, m.encoders], 1)
    if m.covariates is None:
        return rows_csv_text(COLUMNS, data)
    names, extra = covariate_table(m.covariates)
    return rows_csv_text(COLUMNS + names, np.concatenate([data, extra], 1))


def write_csv(m: Measurements, path: str | Path) -> None:
    """Write the CSV and, when there is metadata, its sidecar JSON; both atomically."""
    write_campaign(path, to_csv_text(m), m.metadata)


def read_csv(path: str | Path, metadata: bool = True) -> Measurements:
    """Read a measurement CSV (and its sidecar metadata if present and `metadata`),
    validating every cell."""
    path = Path(path)
    text = read_table_text(path)
    fast = _fast_read(path, text)
    clean = fast is not None and not np.any(np.abs(fast) > PLAUSIBLE_MAGNITUDE)
    covariates = covariates_from_text(path, text, clean)
    if fast is not None and clean:
        return Measurements(
            fast[:, :3],
            fast[:, 3:7],
            fast[:, 7:],
            (read_metadata(metadata_path(path)) if metadata else {}),
            covariates,
        )
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(c.strip() for c in rows[0]):
        raise InputError(f"{path}: empty file, expected a header with columns {','.join(COLUMNS)}")
    # A UTF-8 byte-order mark (spreadsheet exports) is not part of the first column name.
    header = [c.strip().lstrip("\ufeff").strip() for c in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    dupes = sorted({c for c in COLUMNS if header.count(c) > 1})
    if dupes:
        raise InputError(f"{path}: line 1: duplicated column(s) {', '.join(dupes)}")
    where = [header.index(c) for c in COLUMNS]
    body = data_rows(path, rows)
    for line, row in body:
        if len(row) != len(header):
            raise InputError(
                f"{path}: line {line}: {len(row)} fields, the header has {len(header)}"
            )
    if not body:
        raise InputError(f"{path}: no measurement rows after the header")
    data = _fast_cells([[row[k] for k in where] for _, row in body])
    if data is None:  # a bad cell somewhere: find and name it, cell by cell
        named = list(zip(COLUMNS, where, strict=True))
        data = np.array(
            [[parse_cell(path, line, c, row[k].strip()) for c, k in named] for line, row in body]
        )
    norms = np.linalg.norm(data[:, 3:7], axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
    if bad.size:
        line = csv_line(int(bad[0]))
        raise InputError(
            f"{path}: line {line}, columns qw..qz: quaternion norm {norms[bad[0]]:.6g} "
            f"is not 1 (tolerance {QUAT_NORM_TOLERANCE})"
        )
    check_magnitudes(path, data)
    # Kept as written (no renormalisation) so a write-read round trip is bit-identical;
    # quat_to_matrix normalises where a rotation is needed.
    return Measurements(
        data[:, :3],
        data[:, 3:7],
        data[:, 7:],
        (read_metadata(metadata_path(path)) if metadata else {}),
        covariates,
    )


# No hexapod position or drive travel is a kilometre: such a value is a unit or typing
# error, and refused here before it overflows the arithmetic downstream.
PLAUSIBLE_MAGNITUDE = 1e3  # [m]


def check_magnitudes(path: Path, data: Array, columns: tuple[str, ...] = COLUMNS) -> None:
    """InputError at the first cell of `data` (n, len(columns)) beyond PLAUSIBLE_MAGNITUDE."""
    big = np.argwhere(np.abs(data) > PLAUSIBLE_MAGNITUDE)
    if big.size:
        row, col = int(big[0, 0]), int(big[0, 1])
        raise InputError(
            f"{path}: line {csv_line(row)}, column {columns[col]}: "
            f"{data[row, col]:.6g} m is not a plausible value (more than "
            f"{PLAUSIBLE_MAGNITUDE:g} m; units?)"
        )


def _fast_read(path: Path, text: str) -> Array | None:
    """The (n, 13) columns of a clean file by numpy's C parser, or None for the careful path.

    Clean: a header with every column once, then rows of plain numbers with as many
    fields, all finite, every quaternion of unit norm. Anything else (quotes, a bad cell,
    a short row, ...) goes through the cell-by-cell reader, which names the offence.
    numpy parses the file itself, in chunks: a copy of the text in memory would be 4 bytes
    a character (10^6 poses: 1.1 GB).
    """
    end = text.find("\n")
    header = [c.strip().lstrip("\ufeff").strip() for c in text[: max(end, 0)].split(",")]
    if end < 0 or any(header.count(c) != 1 for c in COLUMNS) or '"' in text:
        return None
    where = [header.index(c) for c in COLUMNS]
    # numpy's parser skips empty lines, which would unhinge rows from their line numbers.
    if _CONTENT.search(text, end) is None or _INNER_BLANK.search(text, end) is not None:
        return None
    try:
        raw = np.loadtxt(
            path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64, encoding="utf-8"
        )
    except ValueError:
        return None
    if raw.shape[0] == 0 or raw.shape[1] != len(header) or not np.all(np.isfinite(raw)):
        return None
    data: Array = raw[:, where]
    norms = np.linalg.norm(data[:, 3:7], axis=1)
    return None if np.any(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE) else data


_CONTENT = re.compile(r"\S")
_INNER_BLANK = re.compile(r"\n[ \t\r]*\n\s*\S")


def _fast_cells(cells: list[list[str]]) -> Array | None:
    """All cells as floats in one numpy conversion (~10x faster than float() per cell for
    large files), or None when some cell is not a finite number (the slow path names it)."""
    if any(not plain_number_text(c.strip()) for row in cells for c in row):
        return None
    try:
        data = np.array(cells, dtype=str).astype(np.float64)
    except ValueError:
        return None
    return data if np.all(np.isfinite(data)) else None


def read_metadata(path: Path) -> dict[str, Any]:
    """A sidecar's JSON object ({} when there is none); SidecarError when malformed."""
    if not exists(path):
        return {}
    try:
        meta = read_json(path)
    except InputError as exc:
        raise SidecarError(str(exc)) from None
    if not isinstance(meta, dict):
        raise SidecarError(f"{path}: metadata must be a JSON object")
    return meta
