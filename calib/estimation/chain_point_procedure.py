"""What `python -m calib identify` does with a point CSV of a PUS or RSS machine: the chain
point observation model (calib.estimation.chain_points) as a campaign of the one
procedure (calib.estimation.pipeline), as calib.estimation.point_procedure for UPS legs.

The model checked against the nominal's architecture, one nominal target per measured
one, enough distinct poses; the noise (options, sidecar's "point_noise", the assumed
laser tracker, or estimated: REML of the point and actuator components, the actuator's
in um for PUS carriages and urad for RSS motors); GLS or gls-robust; then the
procedure's tests and honest-uncertainty step, and the Cramer-Rao check of the result.
With `--terms thermal,backlash` the model is extended by the terms
(calib.estimation.terms_model) as additive actuator offsets (m or rad per K, per approach
direction), as for pose data of chains; compliance is refused (no statics).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.chain_points import ChainPointEstimate, ChainPointObservations
from calib.estimation.chain_procedure import (
    ChainDesign,
    check_chain_terms,
    nominal_chains,
)
from calib.estimation.methods import POINT_METHODS
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.pipeline import LegModel, identify_campaign
from calib.estimation.point_procedure import (
    ASSUMED_POINT_NOISE,
    estimated_point_noise,
    fit_points,
)
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_model import TermEstimate, TermModel, TermObservations
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import ACTUATOR_UNITS, chains_of, reported_actuator_unit
from calib.mechanism.terms import TermSettings, check_covariates
from calib.observations.plausibility import stroke_warnings
from calib.observations.points import PointMeasurements, PointNoise
from calib.statistics.adequacy import Adequacy
from calib.statistics.rank import check_determined
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]


def chain_point_observations(
    chains: ChainSet,
    targets: Array,
    m: PointMeasurements,
    noise: PointNoise,
    frame: str,
    source: str = "point measurements",
) -> ChainPointObservations:
    """The chain point observation model, its inputs checked: a noise that can weight, one
    nominal target per measured one (m, 3) [m], enough distinct poses (one-line errors)."""
    noise.require_weighting()
    c0 = np.asarray(targets, dtype=float)
    if c0.shape != (m.n_targets, 3):
        raise CalibError(
            f"targets: the measurements have {m.n_targets} target(s) but the geometry JSON "
            f"gives {c0.shape[0] if c0.ndim == 2 else 'no'} nominal target(s); give one "
            "[x, y, z] per measured target under 'targets'"
        )
    obs = ChainPointObservations(chains, m, noise, c0, frame == "tracker", source)
    obs.check_poses()
    return obs


def identify_chain_points(
    nominal: ChainDesign,
    targets: Array,
    m: PointMeasurements,
    model: int,
    method: str,
    noise: NoiseChoice[PointNoise],
    source: str,
    frame: str,
    nominal_source: str = "nominal",
    settings: TermSettings | None = None,
    terms: TermModel | None = None,
) -> IdentificationResult:
    """Identify a PUS or RSS machine's chains, the tracker (tracker frame) and the targets
    from points, report honestly (module docstring); `settings`: the nominal's reference
    temperature, for the test of unmodelled terms; `terms`: thermal and backlash
    identified too."""
    at = terms.settings if terms else settings or TermSettings()
    campaign = ChainPointCampaign(
        nominal, targets, m, model, noise.noise, source, frame, nominal_source, at, terms
    )
    return identify_campaign(campaign, method, noise)


@dataclass(frozen=True, eq=False)
class ChainPointCampaign:
    """Point data of a PUS or RSS machine for the one procedure
    (calib.estimation.pipeline.Campaign), with the terms `terms` (thermal, backlash) if
    given; `noise` the choice's, to check the data with."""

    nominal: ChainDesign
    targets: Array
    measurements: PointMeasurements
    model: int
    noise: PointNoise
    source: str
    frame: str
    nominal_source: str = "nominal"
    settings: TermSettings = dataclasses.field(default_factory=TermSettings)
    terms: TermModel | None = None
    assumed_noise: PointNoise = ASSUMED_POINT_NOISE
    exact_fit: str | None = None
    # Thermal growth and backlash are actuator offsets the chains model: the procedure
    # tests for them (no compliance candidate: the chain interface has no statics).
    models_terms = True

    @property
    def encoders(self) -> Array:
        return self.measurements.encoders

    @cached_property
    def chains(self) -> ChainSet:
        """The nominal's chains (CalibError when the model does not fit its architecture)."""
        return nominal_chains(self.nominal, self.model, self.nominal_source)

    @cached_property
    def _points(self) -> ChainPointObservations:
        return chain_point_observations(
            self.chains, self.targets, self.measurements, self.noise, self.frame, self.source
        )

    @cached_property
    def _legs(self) -> LegModel[PointNoise]:
        """The observation model, extended by the terms once the campaign's covariates
        carry them and the poses are enough for them (one-line errors)."""
        if self.terms is None:
            return self._points
        check_covariates(
            self.terms.terms, self.measurements.covariates, self.terms.settings, self.source
        )
        extended = TermObservations(self._points, self.terms)
        extended.check_poses()
        return extended

    def guard(self, method: str) -> None:
        kind = self.chains.architecture
        if method not in POINT_METHODS:
            raise CalibError(
                f"method: {method!r} needs full poses; point measurements of a {kind} "
                f"machine take {' or '.join(POINT_METHODS)}"
            )
        if self.terms is not None:
            check_chain_terms(self.terms, kind)
        self._legs  # noqa: B018 (the checks of the model's construction)

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[PointNoise, str]:
        obs = self._legs if rows is None else self._legs.subset(rows)
        unit = reported_actuator_unit(self.chains.architecture)
        return estimated_point_noise(obs, (("um", 1e6), (unit, 1e6)))

    def check_weights(self, noise: PointNoise) -> None:
        """The Cramer-Rao check needs the fit's covariance: `finish` makes it."""

    def fit(self, method: str, noise: PointNoise) -> IdentificationResult:
        return fit_points(self.observations(noise), method)

    def convergence_hint(self, noise: PointNoise) -> str | None:
        return None

    def observations(self, noise: PointNoise) -> LegModel[PointNoise]:
        return self._legs.with_noise(noise)

    def estimate_of(
        self, result: IdentificationResult
    ) -> ChainPointEstimate | TermEstimate[ChainPointEstimate]:
        if result.targets is None:
            raise CalibError(f"{self.source}: the point identification returned no targets")
        tb = None if result.frames is None else result.frames.base_in_tracker
        estimate = ChainPointEstimate(chains_of(result.design, self.model), tb, result.targets)
        if result.terms is None:
            return estimate
        return TermEstimate(estimate, result.terms.vector())

    def adequacy_at(self, result: IdentificationResult, noise: PointNoise) -> Adequacy | None:
        """GLS gives the test wherever there are residual degrees of freedom."""
        return None

    def data_warnings(self) -> tuple[WarningRecord, ...]:
        unit = ACTUATOR_UNITS[self.chains.architecture]
        return records(WarningCode.STROKE, stroke_warnings(self.nominal, self.encoders, unit))

    def finish(self, result: IdentificationResult, noise: PointNoise) -> IdentificationResult:
        a = self.chains.platform_joints
        radius = float(np.mean(np.linalg.norm(a, axis=1)))
        check_determined(result.covariance, self.chains.parameter_names(), radius, self.source)
        return dataclasses.replace(result, point_noise=noise)
