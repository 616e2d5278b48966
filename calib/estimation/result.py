"""Identification results: the identified design, a per-iteration trace, and the result JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic

import numpy as np
from numpy.typing import NDArray
from typing_extensions import TypeVar

from calib.estimation.status import Status as Status  # where results have always named it
from calib.files.atomic import atomic_write_text
from calib.files.chain_json import chain_design_to_dict
from calib.files.textfile import csv_line
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design, as_model
from calib.mechanism.frames import Frames
from calib.mechanism.terms import TermCoefficients, TermSettings
from calib.observations.noise import PoseNoise
from calib.warning_records import WarningRecord, messages

if TYPE_CHECKING:
    from calib.observations.points import PointNoise
    from calib.statistics.adequacy import Adequacy

Array = NDArray[np.float64]
# The identified geometry's type: UPS unless said (PUS, RSS chains: calib.estimation.chain_model).
D = TypeVar("D", bound=Design | PusDesign | RssDesign, default=Design)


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
class IdentificationResult(Generic[D]):
    """The outcome of an identification.

    Attributes:
        design: the identified geometry (UPS, PUS or RSS).
        model: 36, 42 or 48 parameters (UPS); 54 or 60 (PUS), 66 (RSS).
        method: the estimator, as named by `--method` ("paper", "gls", "gls-robust").
        status: how the iterations ended (Status).
        iterations: Gauss-Newton steps taken.
        residual_rms: RMS of the final inverse-kinematic residuals [m].
        parameter_std: (model,) standard deviations of theta [SI], in theta order (of the
            gauge-fixed parameters when the frames were identified).
        covariance: (model, model) covariance of theta [SI^2].
        condition_number: of the (weighted) residual Jacobian at the solution.
        residuals: (n, 6) final inverse-kinematic residuals [m].
        trace: the per-iteration records.
        outliers: row indices (0-based) down-weighted as outliers, if any.
        notes: what the estimator assumed (e.g. the noise it weighted by).
        frames: the identified measuring frames (tracker frame), None in the base frame.
        frame_covariance: (12, 12) covariance of the frame increments (calib.estimation.problem), or
        None.
        adequacy: the model-adequacy test of the whitened residuals, None if not run.
        noise: the noise the residuals were weighted by (estimated with `--noise estimate`).
        warnings: what the user must see (calib.warning_records, one line each): the data
            do not fit the model, a joint far from nominal, readings outside the stroke...
        targets: (m, 3) identified target points in the platform frame [m] (point
            trackers), or None. target_std: (m, 3) their std [m].
        noise_origin: where the noise came from (calib.estimation.noise_source.KINDS), or None.
        point_noise: a point tracker's noise the residuals were weighted by, or None.
        terms: the identified non-geometric term coefficients (calib.mechanism.terms), or
            None; parameter_std and covariance then cover theta and them (6 per term).
        term_settings: the reference temperature and load the terms were identified with.
    """

    design: D
    model: int
    method: str
    status: Status
    iterations: int
    residual_rms: float
    parameter_std: Array
    covariance: Array
    condition_number: float
    residuals: Array
    trace: tuple[IterationRecord, ...]
    outliers: tuple[int, ...] = ()
    notes: tuple[str, ...] = field(default=())
    frames: Frames | None = None
    frame_covariance: Array | None = None
    adequacy: Adequacy | None = None
    noise: PoseNoise | None = None
    warnings: tuple[WarningRecord, ...] = field(default=())
    targets: Array | None = None
    target_std: Array | None = None
    noise_origin: str | None = None
    point_noise: PointNoise | None = None
    terms: TermCoefficients | None = None
    term_settings: TermSettings | None = None

    @property
    def theta(self) -> Array:
        """(model,) identified parameters (chains: unit vectors in the chart at themselves,
        calib.mechanism.chains.tangent)."""
        if isinstance(self.design, Design):
            return self.design.to_theta(as_model(self.model))
        return chains_of(self.design, self.model).to_theta()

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
        out = chain_design_to_dict(self.design, scales=self.model in (48, 60))
        out.update(
            model=self.model,
            method=self.method,
            status=self.status,
            iterations=self.iterations,
            residual_rms=self.residual_rms,
            parameter_std=[float(v) if np.isfinite(v) else None for v in self.parameter_std],
            condition_number=self.condition_number,
            # Data rows as users count them (1 = first row after the CSV header), kept for
            # files read before; the file lines are what every message names.
            outlier_rows=[i + 1 for i in self.outliers],
            outlier_lines=[csv_line(i) for i in self.outliers],
            notes=list(self.notes),
            warnings=messages(self.warnings),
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
        if self.frames is not None:
            out.update(self.frames.to_dict())
            out["frame"] = "tracker"
        if self.targets is not None:
            # Point trackers: the targets are geometry; there is no measured target frame.
            out.pop("marker_in_platform", None)
            out["targets"] = self.targets.tolist()
            if self.target_std is not None:
                out["target_std"] = self.target_std.tolist()
        if self.terms is not None:
            out.update(self.terms.to_dict())
            if self.term_settings is not None:
                out.update(self.term_settings.to_dict())
        if self.adequacy is not None:
            out["adequacy"] = self.adequacy.to_dict()
            if self.noise_origin == "estimated":
                # The noise was fitted to these residuals: chi-square / dof is 1 by
                # construction, so nothing was tested (the figures stay for reference).
                out["adequacy"].update(passed=None, tested=False)
        if self.noise is not None:
            out["noise"] = self.noise.to_metadata()["noise"]
        if self.point_noise is not None:
            out.update(self.point_noise.to_metadata())
        if self.noise_origin is not None:
            out["noise_origin"] = self.noise_origin
        return out


def write_result(result: IdentificationResult, path: str | Path) -> None:
    """Write the identification result JSON atomically."""
    atomic_write_text(path, json.dumps(result.to_dict(), indent=2, allow_nan=False) + "\n")
