"""Point measurements: reflector positions seen by a laser tracker, and encoder readings.

CSV (DESIGN.md), one row per pose, header required, extra columns allowed:

    x1,y1,z1,...,xm,ym,zm,q1,...,q6

target k's position in the tracker frame (m) and the encoder readings (m). A file with a
`qw` column is a pose file (calib.observations.poses), one with `x1` a point file. The noise
travels in the sidecar `<name>.meta.json` under `"point_noise"` (see PointNoise).
"""

from __future__ import annotations

import collections
import csv
import io
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError
from calib.files.textfile import data_rows, parse_cell, read_table_text, read_text
from calib.mechanism.terms import Covariates
from calib.observations.covariates import covariate_table, covariates_from_text
from calib.observations.noise import sigma_value
from calib.observations.poses import (
    check_magnitudes,
    metadata_path,
    read_metadata,
    rows_csv_text,
    write_campaign,
)

Array = NDArray[np.float64]
# A laser tracker follows a handful of reflectors; each adds 3 unknowns and 3 columns
# per pose, so thousands would exhaust the memory of the point estimators.
MAX_TARGETS = 1000
ENCODER_COLUMNS: tuple[str, ...] = tuple(f"q{i}" for i in range(1, 7))
NOISE_KEY = "point_noise"
NOISE_FIELDS: tuple[str, ...] = ("sigma_point", "distance_coefficient", "sigma_encoder")


def point_columns(m: int) -> tuple[str, ...]:
    """x1, y1, z1, ..., xm, ym, zm."""
    return tuple(f"{c}{k}" for k in range(1, m + 1) for c in "xyz")


@dataclass(frozen=True)
class PointNoise:
    """Noise of a point tracker and the encoders.

    Per coordinate of each point, std `sigma_point + distance_coefficient * d` [m] with d
    the distance from the tracker (a laser tracker's angular noise grows with range);
    encoders `sigma_encoder` [m] per leg.
    """

    sigma_point: float
    distance_coefficient: float = 0.0
    sigma_encoder: float = 0.0

    def __post_init__(self) -> None:
        for name in NOISE_FIELDS:
            value = sigma_value(f"point noise {name}", getattr(self, name))
            object.__setattr__(self, name, value)

    @property
    def can_weight(self) -> bool:
        """True when every point coordinate has a positive variance (noise-free data: no)."""
        return self.sigma_point > 0 or self.distance_coefficient > 0

    def require_weighting(self) -> None:
        """Raise InputError unless `can_weight`."""
        if not self.can_weight:
            raise InputError(
                "point noise: sigma_point and distance_coefficient are both 0; the points "
                "cannot be weighted (give a positive point sigma)"
            )

    def describe(self, encoder_unit: str = "um") -> str:
        """A one-line description in um (the encoder's in `encoder_unit`, "urad" for a
        rotary actuator read in rad)."""
        text = f"point sigma {self.sigma_point * 1e6:.4g} um"
        if self.distance_coefficient:
            text += f" + {self.distance_coefficient * 1e6:.4g} um/m of range"
        return text + f", encoder sigma {self.sigma_encoder * 1e6:.4g} {encoder_unit}"

    def to_metadata(self) -> dict[str, Any]:
        return {NOISE_KEY: {name: getattr(self, name) for name in NOISE_FIELDS}}


def point_noise_from_metadata(metadata: Mapping[str, Any], source: str) -> PointNoise | None:
    """The noise recorded under "point_noise", or None; malformed entries name `source`."""
    entry = metadata.get(NOISE_KEY)
    if entry is None:
        return None
    if not isinstance(entry, Mapping):
        raise InputError(
            f"{source}: '{NOISE_KEY}' must be an object with {', '.join(NOISE_FIELDS)}"
        )
    unknown = sorted(set(entry) - set(NOISE_FIELDS))
    if unknown:
        raise InputError(f"{source}: '{NOISE_KEY}' has unknown field(s) {', '.join(unknown)}")
    try:
        return PointNoise(**dict(entry))
    except (InputError, TypeError) as exc:
        raise InputError(f"{source}: {exc}") from None


@dataclass(frozen=True, eq=False)
class PointMeasurements:
    """One campaign of point measurements.

    Attributes:
        points: (n, m, 3) target positions in the tracker frame [m].
        encoders: (n, 6) drive displacements read by the encoders [m].
        metadata: provenance (JSON-serialisable).
        covariates: the term covariates recorded with the points (temperature, approach
            direction, payload: calib.observations.covariates), or None.
    """

    points: Array
    encoders: Array
    metadata: Mapping[str, Any] = field(default_factory=dict)
    covariates: Covariates | None = None

    def __post_init__(self) -> None:
        y = np.array(self.points, dtype=float)
        q = np.array(self.encoders, dtype=float)
        if y.ndim != 3 or y.shape[2] != 3 or y.shape[1] < 1:
            raise InputError(f"point measurements: expected points (n, m, 3), got {y.shape}")
        if q.shape != (y.shape[0], 6):
            raise InputError(
                f"point measurements: expected encoders ({y.shape[0]}, 6), got {q.shape}"
            )
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(q))):
            raise InputError("point measurements: non-finite value")
        y.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "points", y)
        object.__setattr__(self, "encoders", q)
        object.__setattr__(self, "metadata", dict(self.metadata))
        if self.covariates is not None:
            for name, arr in vars(self.covariates).items():
                if isinstance(arr, np.ndarray) and arr.shape[0] != y.shape[0]:
                    raise InputError(
                        f"point measurements covariates {name}: {arr.shape[0]} rows, "
                        f"not {y.shape[0]}"
                    )

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_targets(self) -> int:
        return int(self.points.shape[1])

    def data_rows(self) -> Array:
        """(n, 3m + 6) the file's numbers per row: the points, then the encoders."""
        out: Array = np.concatenate([self.points.reshape(len(self), -1), self.encoders], 1)
        return out

    def subset(self, rows: ArrayLike) -> PointMeasurements:
        idx = np.asarray(rows)
        cov = None if self.covariates is None else self.covariates.subset(idx)
        return PointMeasurements(self.points[idx], self.encoders[idx], self.metadata, cov)


def is_point_file(path: str | Path) -> bool:
    """True when the CSV header has `x1` and no `qw` (DESIGN.md)."""
    text = read_text(Path(path))
    header = [c.strip().lstrip("\ufeff") for c in next(csv.reader(io.StringIO(text)), [])]
    return "x1" in header and "qw" not in header


def to_csv_text(m: PointMeasurements) -> str:
    """The CSV text (repr precision: a write-read round trip is bit-identical)."""
    rows = np.concatenate([m.points.reshape(len(m), -1), m.encoders], axis=1)
    columns = (*point_columns(m.n_targets), *ENCODER_COLUMNS)
    if m.covariates is None:
        return rows_csv_text(columns, rows)
    names, extra = covariate_table(m.covariates)
    return rows_csv_text(columns + names, np.concatenate([rows, extra], 1))


def write_point_csv(m: PointMeasurements, path: str | Path) -> None:
    """Write the CSV and, when there is metadata, its sidecar JSON; both atomically."""
    write_campaign(path, to_csv_text(m), m.metadata)


def read_point_csv(path: str | Path, metadata: bool = True) -> PointMeasurements:
    """Read a point CSV (and its sidecar metadata if present and `metadata`), validating
    every cell."""
    path = Path(path)
    text = read_table_text(path)
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or not any(c.strip() for c in rows[0]):
        raise InputError(f"{path}: empty file, expected a header x1,y1,z1,...,q1,...,q6")
    header = [c.strip().lstrip("\ufeff") for c in rows[0]]
    names = collections.Counter(header)  # counted once: a header may have many columns
    m = 0
    while f"x{m + 1}" in names and m <= MAX_TARGETS:
        m += 1
    if m > MAX_TARGETS:
        raise InputError(f"{path}: line 1: more than the {MAX_TARGETS} targets allowed")
    if m == 0:
        raise InputError(f"{path}: line 1: no target columns x1,y1,z1")
    columns = (*point_columns(m), *ENCODER_COLUMNS)
    missing = [c for c in columns if c not in names]
    if missing:
        raise InputError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    dupes = sorted({c for c in columns if names[c] > 1})
    if dupes:
        raise InputError(f"{path}: line 1: duplicated column(s) {', '.join(dupes)}")
    first = {c: k for k, c in reversed(list(enumerate(header)))}
    where = [first[c] for c in columns]
    values: list[list[float]] = []
    for line, row in data_rows(path, rows):
        if len(row) != len(header):
            raise InputError(
                f"{path}: line {line}: {len(row)} fields, the header has {len(header)}"
            )
        values.append(
            [parse_cell(path, line, c, row[k].strip()) for c, k in zip(columns, where, strict=True)]
        )
    if not values:
        raise InputError(f"{path}: no measurement rows after the header")
    data = np.array(values)
    check_magnitudes(path, data, columns)
    meta = read_metadata(metadata_path(path)) if metadata else {}
    covariates = covariates_from_text(path, text)
    return PointMeasurements(data[:, : 3 * m].reshape(-1, m, 3), data[:, 3 * m :], meta, covariates)
