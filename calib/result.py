"""Identification results: the identified design, a per-iteration trace, and the result JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.atomic import atomic_write_text
from calib.geometry import Design
from calib.geometry_io import design_to_dict

Array = NDArray[np.float64]


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of an identification.

    Attributes:
        iteration: 1-based index.
        residual_rms: RMS of the inverse-kinematic residuals before the step [m].
        step_norm: Euclidean norm of the parameter step [m].
        cost: the objective minimised, before the step (method-specific units).
    """

    iteration: int
    residual_rms: float
    step_norm: float
    cost: float


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """The outcome of an identification.

    Attributes:
        design: the identified geometry.
        model: 36 or 42 parameters.
        method: the estimator, as named by `--method` ("paper", "gls", "gls-robust").
        status: "converged" or "max_iterations".
        iterations: Gauss-Newton steps taken.
        residual_rms: RMS of the final inverse-kinematic residuals [m].
        parameter_std: (model,) standard deviations of theta [m], in theta order.
        covariance: (model, model) covariance of theta [m^2].
        condition_number: of the (weighted) residual Jacobian at the solution.
        residuals: (n, 6) final inverse-kinematic residuals [m].
        trace: the per-iteration records.
        outliers: row indices (0-based) down-weighted as outliers, if any.
        notes: what the estimator assumed (e.g. the noise it weighted by).
    """

    design: Design
    model: int
    method: str
    status: str
    iterations: int
    residual_rms: float
    parameter_std: Array
    covariance: Array
    condition_number: float
    residuals: Array
    trace: tuple[IterationRecord, ...]
    outliers: tuple[int, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def theta(self) -> Array:
        """(model,) identified parameters."""
        return self.design.to_theta(36 if self.model == 36 else 42)

    def describe(self) -> str:
        """A one-line summary in report units: iterations, status, residual RMS, condition."""
        return (
            f"identified {self.model} parameters ({self.method}) from {self.residuals.shape[0]}"
            f" poses: {self.iterations} iterations, status {self.status},"
            f" residual RMS {self.residual_rms * 1e6:.6g} um,"
            f" condition number {self.condition_number:.4g}"
        )

    def to_dict(self) -> dict[str, Any]:
        """The result JSON object of DESIGN.md (plus status, trace, outliers and notes).

        An unknown standard deviation (no residual degrees of freedom) is written as null.
        """
        out = design_to_dict(self.design)
        out.update(
            model=self.model,
            method=self.method,
            status=self.status,
            iterations=self.iterations,
            residual_rms=self.residual_rms,
            parameter_std=[float(v) if np.isfinite(v) else None for v in self.parameter_std],
            condition_number=self.condition_number,
            # Data rows as users count them (1 = first row after the CSV header).
            outlier_rows=[i + 1 for i in self.outliers],
            notes=list(self.notes),
            trace=[
                {
                    "iteration": r.iteration,
                    "residual_rms": r.residual_rms,
                    "step_norm": r.step_norm,
                    "cost": r.cost,
                }
                for r in self.trace
            ],
        )
        return out


def write_result(result: IdentificationResult, path: str | Path) -> None:
    """Write the identification result JSON atomically."""
    atomic_write_text(path, json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n")
