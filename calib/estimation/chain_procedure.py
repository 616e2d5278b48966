"""What `calib identify` does with pose data of a PUS or RSS machine: the chain campaign
of the one procedure (calib.estimation.pipeline).

The guards: the model checked against the nominal's architecture, the method (GLS,
gls-robust, the paper's per-chain method in the base frame: calib.estimation.chain_paper),
distinct poses, and in the base frame every rod closing its loop (actuators in the
wrong unit, columns swapped); then the procedure's steps on the chain observation model
(calib.estimation.chain_model): the noise (given, from the sidecar, assumed, or
estimated by REML of the model's components), the fit, readings outside the stroke, the
unmodelled-term tests through the chain's dr/dq (an additive actuator offset), the
honest-uncertainty step (adequacy, variance factor, the per-chain actuator trends).
Poses in the base frame (no gauge: every chain's block is identifiable, DESIGN.md) or a
target's in the tracker's frame (both frames identified too, in the gauge of
calib.estimation.chain_gauge).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, InputError
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.estimation.chain_paper import identify_chains_paper
from calib.estimation.core import identify
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.observation import free_unknowns
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.pipeline import LegModel, identify_campaign
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import RobustOptions, robust_fit
from calib.estimation.terms_model import TermEstimate, TermModel, TermObservations
from calib.files.textfile import csv_line
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import ACTUATOR_UNITS, chains_of, reported_actuator_unit
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import N_LEGS
from calib.mechanism.terms import TermSettings, check_covariates
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import (
    PLAUSIBLE_LENGTH_MISMATCH,
    duplicate_warnings,
    exact_fit_warning,
    stroke_warnings,
)
from calib.observations.poses import Measurements
from calib.statistics.adequacy import Adequacy, adequacy_test
from calib.statistics.noise_estimate import (
    COMPONENTS,
    START,
    UNITS,
    ComponentEstimate,
    estimate_model_noise,
)
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]
ChainDesign = PusDesign | RssDesign
# The parameter models of each chain architecture (DESIGN.md "Other architectures").
CHAIN_MODELS = {"PUS": (54, 60), "RSS": (66,)}
CHAIN_METHODS = ("gls", "gls-robust", "paper")
# The per-chain method takes no terms on chains yet.
CHAIN_TERM_METHODS = ("gls", "gls-robust")


def architecture_name(design: ChainDesign) -> str:
    """'PUS' or 'RSS'."""
    return "PUS" if isinstance(design, PusDesign) else "RSS"


def nominal_chains(nominal: ChainDesign, model: int, source: str = "nominal") -> ChainSet:
    """The nominal's chains with `model`; CalibError naming both when they do not fit."""
    kind = architecture_name(nominal)
    allowed = CHAIN_MODELS[kind]
    if model not in allowed:
        raise CalibError(
            f"model: {model} does not fit the nominal's architecture {kind} ({source}); "
            f"{kind} takes --model {' or '.join(map(str, allowed))}"
        )
    return chains_of(nominal, model)


def identify_chain_measurements(
    nominal: ChainDesign,
    measurements: Measurements,
    model: int,
    method: str,
    noise: NoiseChoice[PoseNoise],
    source: str = "measurements",
    frame: str = "base",
    nominal_source: str = "nominal",
    settings: TermSettings | None = None,
    terms: TermModel | None = None,
) -> IdentificationResult[Any]:
    """Guard the data, identify by `method` (CHAIN_METHODS), report honestly (module doc);
    `nominal_source` names the nominal's file in the model's error; `settings`: the
    nominal's reference temperature, for the test of unmodelled terms; `terms`: thermal
    and backlash identified too, as additive actuator offsets (m or rad per K, per
    approach direction)."""
    chains = nominal_chains(nominal, model, nominal_source)
    campaign = (
        ChainCampaign(nominal, chains, measurements, source, frame, settings or TermSettings())
        if terms is None
        else ChainTermCampaign(
            nominal, chains, measurements, source, frame, terms.settings, tm=terms
        )
    )
    return identify_campaign(campaign, method, noise)


@dataclass(frozen=True, eq=False)
class ChainCampaign:
    """PUS / RSS pose data for the one procedure (calib.estimation.pipeline.Campaign): the
    guards of the module docstring, GLS, gls-robust or the paper's per-chain method on
    the chain observation model."""

    nominal: ChainDesign
    chains: ChainSet
    measurements: Measurements
    source: str
    frame: str
    settings: TermSettings
    assumed_noise: PoseNoise = ASSUMED_NOISE
    # Thermal growth and backlash are actuator offsets the chains model: the procedure
    # tests for them (no compliance candidate: the chain interface has no statics).
    models_terms = True

    @property
    def encoders(self) -> Array:
        return self.measurements.encoders

    @property
    def exact_fit(self) -> str | None:
        return exact_fit_warning(len(self.measurements), self.chains.model)

    def guard(self, method: str) -> None:
        kind = self.chains.architecture
        if method not in CHAIN_METHODS:
            raise CalibError(
                f"method: {method} is not supported for {kind} machines yet; choose from "
                + ", ".join(CHAIN_METHODS)
            )
        if method == "paper" and self.frame != "base":
            raise CalibError(
                f"method: paper on a {kind} machine takes poses in the base frame (--frame "
                "base); in the tracker frame use gls or gls-robust"
            )
        check_distinct_poses(self.measurements, self.chains.model // N_LEGS, self.source)
        if self.frame == "base":
            check_chains_consistent(self.chains, self.measurements, self.source)

    def observations(self, noise: PoseNoise) -> LegModel[PoseNoise]:
        return self._chains(noise)

    def _chains(self, noise: PoseNoise) -> ChainObservations:
        tracker = self.frame == "tracker"
        return ChainObservations(self.chains, self.measurements, noise, tracker, self.source)

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[PoseNoise, str]:
        """REML of the chain model's components: the tracker's and the actuator's."""
        obs = self.observations(START)
        obs = obs if rows is None else obs.subset(rows)
        start = np.array([START.sigma_position, START.sigma_rotation, START.sigma_encoder])
        units = (*UNITS[:2], (reported_actuator_unit(self.chains.architecture), 1e6))
        found = ComponentEstimate(*estimate_model_noise(obs, start), COMPONENTS, units)
        return found.noise, found.describe()

    def check_weights(self, noise: PoseNoise) -> None:
        """The distinct poses (guard) stand for the rank here."""

    def fit(self, method: str, noise: PoseNoise) -> IdentificationResult[Any]:
        obs = self.observations(noise)
        if method == "gls":
            return identify(obs, SolverOptions())
        if method == "paper":
            return identify_chains_paper(self.chains, self.measurements)
        return robust_fit(obs, SolverOptions(), RobustOptions())

    def convergence_hint(self, noise: PoseNoise) -> str | None:
        return None

    def estimate_of(
        self, result: IdentificationResult[Any]
    ) -> ChainEstimate | TermEstimate[ChainEstimate]:
        return ChainEstimate(chains_of(result.design, self.chains.model), result.frames)

    def adequacy_at(self, result: IdentificationResult[Any], noise: PoseNoise) -> Adequacy | None:
        """The paper's objective is unweighted: the adequacy test at its solution, weighted."""
        obs = self.observations(noise)
        at: Any = self.estimate_of(result)
        w = obs.linearise(at).whitened
        unknowns = free_unknowns(obs)
        return adequacy_test(w, unknowns) if w.size > unknowns else None

    def data_warnings(self) -> tuple[WarningRecord, ...]:
        m, unit = self.measurements, ACTUATOR_UNITS[self.chains.architecture]
        stroke = records(WarningCode.STROKE, stroke_warnings(self.nominal, m.encoders, unit))
        return (*stroke, *records(WarningCode.DUPLICATE_ROWS, duplicate_warnings(m)))

    def finish(
        self, result: IdentificationResult[Any], noise: PoseNoise
    ) -> IdentificationResult[Any]:
        return result


@dataclass(frozen=True, eq=False)
class ChainTermCampaign(ChainCampaign):
    """PUS / RSS pose data with the terms `tm` (thermal, backlash) as additive actuator
    offsets (calib.estimation.terms_model over the chain observation model): the chain
    guards and the covariates' (calib.mechanism.terms.check_covariates), GLS or
    gls-robust."""

    tm: TermModel = field(kw_only=True)

    def guard(self, method: str) -> None:
        kind = self.chains.architecture
        check_chain_terms(self.tm, kind)
        if method not in CHAIN_TERM_METHODS:
            raise CalibError(
                f"method: {method} does not take --terms on a {kind} machine; use "
                + " or ".join(CHAIN_TERM_METHODS)
            )
        super().guard(method)
        m = self.measurements
        check_covariates(self.tm.terms, m.covariates, self.tm.settings, self.source)
        check_distinct_poses(m, self.chains.model // N_LEGS + len(self.tm.terms), self.source)

    def observations(self, noise: PoseNoise) -> LegModel[PoseNoise]:
        return TermObservations(self._chains(noise), self.tm)

    def estimate_of(
        self, result: IdentificationResult[Any]
    ) -> ChainEstimate | TermEstimate[ChainEstimate]:
        coefficients = result.terms.vector() if result.terms else np.zeros(self.tm.size)
        base = ChainEstimate(chains_of(result.design, self.chains.model), result.frames)
        return TermEstimate(base, coefficients)


def check_chain_terms(tm: TermModel, kind: str) -> None:
    """CalibError naming compliance, which chains cannot model (no statics)."""
    if "compliance" in tm.terms:
        raise CalibError(
            f"--terms compliance on a {kind} machine: not supported (the chain model "
            "gives no leg forces); thermal and backlash are"
        )


def check_chains_consistent(chains: ChainSet, m: Measurements, source: str) -> None:
    """InputError naming the first line and leg whose rod, at the measured pose and
    actuator reading, is further than PLAUSIBLE_LENGTH_MISMATCH of its length from
    closing the loop: a wrong unit (mm, degrees), column order, file or nominal, not a
    geometric error (real ones are a few per mille of a rod)."""
    rods = chains.rod_lengths(m.encoders)
    mismatch = np.abs(chains.residuals(m.positions, m.rotations, m.encoders)) / rods
    bad = np.argwhere(mismatch > PLAUSIBLE_LENGTH_MISMATCH)
    if bad.size:
        row, leg = int(bad[0, 0]), int(bad[0, 1])
        unit = ACTUATOR_UNITS[chains.architecture]
        raise InputError(
            f"{source}: line {csv_line(row)}, column q{leg + 1}: the rod of leg {leg + 1} "
            f"misses its platform joint by {mismatch[row, leg]:.0%} of its length at the "
            f"measured pose ({bad.shape[0]} of {m.encoders.size} readings off by more than "
            f"{PLAUSIBLE_LENGTH_MISMATCH:.0%}): actuators in {unit}? wrong column order, "
            "file or nominal, or poses in the tracker's frame (--frame tracker)?"
        )
