"""What one run of `python -m bench run` produced: `RunOutcome` (what the experiment
found, which bench.run.record logs) and `RunResult` (that, the files written, the rows
logged and the wall times; its `summary` is the summary JSON)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from bench.run.campaign import AnyMeasurements, Prediction
from bench.run.config import JOINT_SIGMA_NOTE, RunConfig
from bench.run.paths import RunPaths
from bench.run.planned import PlannedPoses
from bench.run.terms import TermErrors
from bench.run.validation import (
    ParameterErrors,
    Validation,
    parameter_figures,
    plan_figures,
    validation_figures,
)
from bench.sim.gauge_truth import RegistrationErrors, TargetErrors, TruthInGauge
from bench.sim.real import RealPlatform
from bench.sim.session import Settled
from calib.estimation.result import IdentificationResult


@dataclass(frozen=True, eq=False)
class Timings:
    """Wall time of the phases [s]."""

    simulation: float
    identification: float
    validation: float
    logging: float

    @property
    def total(self) -> float:
        """Sum of the phases [s]."""
        return self.simulation + self.identification + self.validation + self.logging


@dataclass(frozen=True, eq=False)
class RunOutcome:
    """What one experiment found, before anything is written (what its recording logs).

    Attributes:
        config, seeds: what was run.
        platform: nominal and hidden true design and frames (the bench's truth).
        truth: the truth in the frames the identification reports in.
        calibration: the settled calibration poses (noise-free truth).
        measurements: what the tracker and encoders read at them (poses or points).
        identification: the calib result.
        fk, bench: validations (a) and (b).
        parameters: parameter errors against the truth.
        validation_left_out: validation poses (0-based) left out of both validations,
            where a model's commands leave the stroke.
        registration: identified measuring frames against the truth (tracker frame only).
        targets: a point tracker's nominal and identified reflectors against the truth.
        table: the printed table.
        plan: the planned calibration poses (None: random poses).
        prediction: the planner's figures for them (None without a plan).
        terms: the hidden non-geometric terms against the identified ones (None without
            hidden terms).
    """

    config: RunConfig
    seeds: dict[str, int]
    platform: RealPlatform
    truth: TruthInGauge
    calibration: Settled
    measurements: AnyMeasurements
    identification: IdentificationResult
    fk: Validation
    bench: Validation
    parameters: ParameterErrors
    validation_left_out: tuple[int, ...]
    registration: RegistrationErrors | None
    targets: TargetErrors | None
    table: str
    plan: PlannedPoses | None = None
    prediction: Prediction | None = None
    terms: TermErrors | None = None

    def figures(self) -> dict[str, Any]:
        """Every figure of the printed table (report units: mm, rad; ppm, urad)."""
        out: dict[str, Any] = {
            "validation": {
                "fk": validation_figures(self.fk),
                "bench": validation_figures(self.bench),
            },
            "parameters": parameter_figures(self.parameters),
        }
        if self.registration is not None:
            out["registration"] = self.registration.figures()
        if self.targets is not None:
            out["targets"] = self.targets.figures()
        if self.terms is not None:
            out["terms"] = self.terms.to_dict()
        if self.prediction is not None:
            ev = self.prediction.evaluation
            out["plan"] = plan_figures(ev.figures, ev.random, self.parameters, self.fk, self.bench)
        return out

    def _plan(self, plan: PlannedPoses, prediction: Prediction) -> dict[str, Any]:
        """Where the poses came from (its settings: under config, or here when planned in
        the run) and what the planner says of them (the figures: `figures()["plan"]`)."""
        ev = prediction.evaluation
        made = {} if self.config.plan is not None else {"settings": plan.settings}
        return {
            "source": plan.source,
            "poses": len(plan),
            **made,
            "trace_iterations": None if plan.trace is None else len(plan.trace.criterion),
            "noise": prediction.noise.describe(),
            "notes": list(prediction.notes),
            "outside_box": ev.outside_box,
            "infeasible": ev.infeasible,
            "condition_number": ev.observability.condition_number,
            "weakest": [{"direction": w.description, "std": w.std} for w in ev.weakest],
        }

    def _truth(self) -> dict[str, Any]:
        """The hidden leg scales, measuring frames and reflectors (the summary may hold
        the truth; the reflectors in the true platform frame)."""
        out: dict[str, Any] = {"leg_scales": self.platform.true.leg_scales.tolist()}
        if self.platform.frames is not None:
            out["frames"] = self.platform.frames.to_dict()
            if self.config.tracker == "points":
                out["frames"].pop("marker_in_platform")  # none: points, not a target frame
        if self.platform.targets is not None:
            out["targets"] = self.platform.targets.true.tolist()
        return out


@dataclass(frozen=True, eq=False, kw_only=True)
class RunResult(RunOutcome):
    """Everything one experiment produced: its outcome, and what writing it took.

    Attributes (beyond RunOutcome's):
        files: the files written (None: none, library use).
        recording_rows: rows logged per Rerun entity (empty without a recording).
        timings: wall time per phase.
    """

    files: RunPaths | None
    recording_rows: dict[str, int]
    timings: Timings

    @classmethod
    def of(
        cls,
        outcome: RunOutcome,
        *,
        files: RunPaths | None,
        recording_rows: dict[str, int],
        timings: Timings,
    ) -> RunResult:
        """The outcome with its files, recording rows and timings."""
        found = {f.name: getattr(outcome, f.name) for f in fields(RunOutcome)}
        return cls(**found, files=files, recording_rows=recording_rows, timings=timings)

    def summary(self) -> dict[str, Any]:
        """The summary JSON object: configuration, seeds, figures, identification, files."""
        ident = self.identification
        out = {
            "config": self.config.to_dict(),
            "notes": [JOINT_SIGMA_NOTE],
            "seeds": {"master": self.config.seed, **self.seeds},
            "figures": self.figures(),
            "identification": {
                "method": ident.method,
                "model": ident.model,
                "frame": self.config.frame,
                "tracker": self.config.tracker,
                "status": ident.status,
                "iterations": ident.iterations,
                "residual_rms_m": ident.residual_rms,
                "condition_number": ident.condition_number,
            },
            "bench": {
                "settle_steps_max": int(self.calibration.steps.max()),
                "loop_gap_max_m": float(self.calibration.loop_gap.max()),
                "validation_left_out": list(self.validation_left_out),
            },
            "truth": self._truth(),
            "files": {} if self.files is None else self.files.to_dict(),
            "recording_rows": self.recording_rows,
            "timings_s": {**asdict(self.timings), "total": self.timings.total},
        }
        if self.plan is not None and self.prediction is not None:
            out["plan"] = self._plan(self.plan, self.prediction)
        return out
