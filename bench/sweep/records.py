"""The sweep's data: one record per trial (what the journal holds) and one table row per
(number of poses, level, estimator) (what sweep.json and sweep.csv hold).

Both keep the JSON layout of earlier versions field for field, so journals written
before resume and the output files read as before.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from calib.errors import InputError

TrialKey = tuple[int, int, int, int]  # (pose-count index, level, draw, trial)


@dataclass(frozen=True)
class EstimatorTrial:
    """One estimator's outcome in one trial.

    Attributes:
        error: theta_hat - theta_true (p,) [SI], in the gauge of the identification.
        z: error / the estimator's reported std (p,).
        val_position_ms, val_rotation_ms: mean squared validation pose error [m^2, rad^2].
        iterations: the estimator's iterations. converged: it reported convergence.
    """

    error: tuple[float, ...]
    z: tuple[float, ...]
    val_position_ms: float
    val_rotation_ms: float
    iterations: int
    converged: bool


@dataclass(frozen=True)
class TrialRecord:
    """A finished trial: its key and each estimator's outcome (by method name)."""

    key: TrialKey
    estimators: Mapping[str, EstimatorTrial]

    def to_json(self) -> dict[str, Any]:
        """The journal line's object: {"key": [...], "<method>": {...}, ...}."""
        out: dict[str, Any] = {"key": list(self.key)}
        for name, trial in self.estimators.items():
            entry = dataclasses.asdict(trial)
            entry["error"], entry["z"] = list(trial.error), list(trial.z)
            out[name] = entry
        return out

    @classmethod
    def from_json(cls, obj: Any, where: str) -> TrialRecord:
        """A record read back; InputError naming `where` (file and line) when malformed."""
        try:
            key = tuple(int(k) for k in obj["key"])
            if len(key) != 4:
                raise ValueError
            estimators = {
                name: EstimatorTrial(
                    error=tuple(float(v) for v in entry["error"]),
                    z=tuple(float(v) for v in entry["z"]),
                    val_position_ms=float(entry["val_position_ms"]),
                    val_rotation_ms=float(entry["val_rotation_ms"]),
                    iterations=int(entry["iterations"]),
                    converged=bool(entry["converged"]),
                )
                for name, entry in obj.items()
                if name != "key"
            }
        except (KeyError, TypeError, ValueError, AttributeError):
            raise InputError(f"{where}: malformed journal record") from None
        return cls((key[0], key[1], key[2], key[3]), estimators)


@dataclass(frozen=True)
class SweepRow:
    """One row of the table (definitions: bench.sweep.table.DEFINITIONS); None where a
    figure does not apply (sigma_rotation of a point tracker, predicted_std of the paper's
    method in the tracker frame, the scale figures below model 48 and of RSS and PUS 54);
    the angle and before figures are a PUS or RSS sweep's."""

    n_poses: int
    sigma_position: float
    sigma_rotation: float | None
    sigma_encoder: float
    estimator: str
    trials: int
    rmse: float
    bound_std: float
    ratio: float
    predicted_std: float | None
    rmse_over_predicted: float | None
    z_rms: float
    val_position_rms: float
    val_rotation_rms: float
    mean_iterations: float
    converged_fraction: float
    scale_rmse: float | None = None
    scale_bound_std: float | None = None
    scale_ratio: float | None = None
    thermal_rmse: float | None = None
    thermal_bound_std: float | None = None
    thermal_ratio: float | None = None
    thermal_z_rms: float | None = None
    backlash_rmse: float | None = None
    backlash_bound_std: float | None = None
    backlash_ratio: float | None = None
    backlash_z_rms: float | None = None
    compliance_rmse: float | None = None
    compliance_bound_std: float | None = None
    compliance_ratio: float | None = None
    compliance_z_rms: float | None = None
    angle_rmse: float | None = None
    angle_bound_std: float | None = None
    angle_ratio: float | None = None
    before_position_rms: float | None = None
    before_rotation_rms: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The row as sweep.json holds it (and as bench.recording.record_sweep reads it);
        the terms' and the chains' figures only when the sweep has them."""
        out = dataclasses.asdict(self)
        for name in OPTIONAL_COLUMNS:
            if out[name] is None:
                out.pop(name)
        return out


# The CSV's columns: the row's fields, in order; the terms' and the chains' only when a
# row has them.
TERM_COLUMNS: tuple[str, ...] = tuple(
    f"{t}_{k}"
    for t in ("thermal", "backlash", "compliance")
    for k in ("rmse", "bound_std", "ratio", "z_rms")
)
CHAIN_COLUMNS: tuple[str, ...] = (
    "angle_rmse", "angle_bound_std", "angle_ratio", "before_position_rms", "before_rotation_rms",
)  # fmt: skip
OPTIONAL_COLUMNS: tuple[str, ...] = TERM_COLUMNS + CHAIN_COLUMNS
CSV_COLUMNS: tuple[str, ...] = tuple(
    f.name for f in fields(SweepRow) if f.name not in OPTIONAL_COLUMNS
)
