"""What `python -m calib identify` does with a point CSV: the point observation model
(calib.estimation.point_problem) as a campaign of the one procedure
(calib.estimation.pipeline).

The noise to weight by (options, else the sidecar's "point_noise", else an assumed laser
tracker with the std then scaled by the a-posteriori variance factor, or estimated from
the residuals: calib.statistics.noise_estimate, as for poses, again on the poses kept
when gls-robust rejects some), GLS (calib.estimation.core) or gls-robust
(calib.estimation.robust, the pose rules with 3m residuals per pose), then the
procedure's honest-uncertainty step, the unmodelled-term tests and the guards.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.core import identify
from calib.estimation.methods import POINT_METHODS
from calib.estimation.noise_source import NoiseChoice, NoiseComponents, resolve_noise
from calib.estimation.paper import SolverOptions
from calib.estimation.pipeline import LegModel, identify_campaign
from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import RobustOptions, robust_fit
from calib.estimation.terms_model import TermEstimate, TermModel
from calib.estimation.terms_points import point_leg_lengths, point_terms
from calib.mechanism.design import Design, Model, check_model, parameter_names
from calib.mechanism.frames import check_frame
from calib.mechanism.terms import TermSettings
from calib.observations.noise import PoseNoise, check_plausible
from calib.observations.plausibility import stroke_warnings
from calib.observations.points import (
    NOISE_KEY,
    PointMeasurements,
    PointNoise,
    point_noise_from_metadata,
)
from calib.statistics.adequacy import Adequacy
from calib.statistics.noise_estimate import ComponentEstimate, estimate_model_noise
from calib.statistics.rank import check_determined
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]
# A laser tracker of the class the bench simulates (bench.sim.sensors); encoders exact.
ASSUMED_POINT_NOISE = PointNoise(sigma_point=10e-6, distance_coefficient=0.0, sigma_encoder=0.0)
_VCE_START = PointNoise(10e-6, 0.0, 1e-6)
_COMPONENTS = ("point", "encoder")
_UNITS = (("um", 1e6), ("um", 1e6))


# What a point campaign weights by (calib.estimation.noise_source.NoiseChoice).
PointNoiseChoice = NoiseChoice[PointNoise]


def _plausible(noise: PointNoise, m: PointMeasurements, names: Mapping[str, str]) -> None:
    """The pose bounds on one target's motion (a point sigma as a position sigma)."""
    as_pose = PoseNoise(noise.sigma_point, 0.0, noise.sigma_encoder)
    check_plausible(
        as_pose, m.points[:, 0], m.encoders,
        {"sigma_position": names["sigma_point"], "sigma_encoder": names["sigma_encoder"]},
    )  # fmt: skip


# The noise model of a point tracker, for the one resolution (resolve_point_noise).
POINT_NOISE = NoiseComponents[PointNoise, PointMeasurements](
    fields={"--noise-pos": "sigma_point", "--noise-enc": "sigma_encoder"},
    refused={
        "--noise-rot": "does not apply to point measurements (a reflector has no "
        "orientation); give --noise-pos (per coordinate) and --noise-enc"
    },
    key=NOISE_KEY,
    read=point_noise_from_metadata,
    assumed=ASSUMED_POINT_NOISE,
    # The variance components need a positive start for both (the encoder's 0 would
    # leave its cofactor unweighted).
    estimate_start=_VCE_START,
    level=frozenset({"sigma_point"}),
    remedy="give a positive point sigma (--noise-pos, per coordinate)",
    plausible=_plausible,
)  # fmt: skip


def resolve_point_noise(
    m: PointMeasurements,
    source: str,
    sigma_point: float | None = None,
    sigma_rotation: float | None = None,
    sigma_encoder: float | None = None,
    estimate: bool = False,
    encoder_unit: str = "um",
) -> PointNoiseChoice:
    """The noise of a point campaign (calib.estimation.noise_source.resolve_noise), its
    sentences giving the encoder sigma in `encoder_unit` (reported_actuator_unit)."""
    options = (sigma_point, sigma_rotation, sigma_encoder)
    components = dataclasses.replace(POINT_NOISE, encoder_unit=encoder_unit)
    return resolve_noise(components, m, m.metadata, source, options, estimate)


def point_observations(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model,
    noise: PointNoise | None,
    frame: str,
    source: str = "point measurements",
) -> PointObservations:
    """The point observation model, its inputs checked: a noise that can weight, one
    nominal target per measured one (m, 3) [m], enough distinct poses (one-line errors)."""
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError("noise: identification from points needs the point and encoder noise")
    noise.require_weighting()
    c0 = np.asarray(targets, dtype=float)
    if c0.shape != (m.n_targets, 3):
        raise CalibError(
            f"targets: the measurements have {m.n_targets} target(s) but the geometry JSON "
            f"gives {c0.shape[0] if c0.ndim == 2 else 'no'} nominal target(s); give one "
            "[x, y, z] per measured target under 'targets'"
        )
    obs = PointObservations(nominal, m, model, noise, c0, frame == "tracker", source)
    obs.check_poses()
    return obs


def identify_points(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model = 36,
    noise: PointNoise | None = None,
    frame: str = "tracker",
    options: SolverOptions | None = None,
    source: str = "point measurements",
    weights: Array | None = None,
) -> IdentificationResult:
    """Identify geometry, base_in_tracker and targets from points by GLS (the one core).

    Args:
        nominal: starting geometry and gauge reference.
        targets: (m, 3) nominal target positions in the platform frame [m].
        m: the point measurements (m targets per pose).
        noise: point and encoder noise to weight by (required).
        frame: "tracker" (points in the tracker's frame) or "base".
        weights: (n,) in [0, 1] per pose, or None.

    The result's `targets` are the identified ones, `frames.base_in_tracker` the frame
    (identity in the base frame), and `parameter_std` that of the gauge-fixed theta.
    """
    obs = point_observations(nominal, targets, m, model, noise, frame, source)
    return identify(obs, options or SolverOptions(), weights)


def identify_point_measurements(
    nominal: Design,
    targets: Array,
    m: PointMeasurements,
    model: Model,
    method: str,
    noise: PointNoiseChoice,
    source: str,
    frame: str,
    terms: TermModel | None = None,
    settings: TermSettings | None = None,
) -> IdentificationResult:
    """Identify from points, report honestly (module docstring); `terms`: the
    non-geometric terms identified too (calib.estimation.terms_points); `settings`: the
    nominal's reference temperature and load, for the test of unmodelled terms
    (calib.statistics.term_tests) when `terms` is None."""
    at = terms.settings if terms else settings or TermSettings()
    campaign = PointCampaign(nominal, targets, m, model, noise.noise, source, frame, terms, at)
    return identify_campaign(campaign, method, noise)


def estimated_point_noise(
    obs: LegModel[PointNoise], units: tuple[tuple[str, float], ...] = _UNITS
) -> tuple[PointNoise, str]:
    """The point and encoder noise of any point model estimated from its residuals (REML,
    calib.statistics.noise_estimate), and the note that says so (`units`: each sigma's
    (unit, factor) in it)."""
    sigma = np.array([_VCE_START.sigma_point, _VCE_START.sigma_encoder])
    found = ComponentEstimate(
        *estimate_model_noise(obs.with_noise(_VCE_START), sigma), _COMPONENTS, units
    )
    return found.noise, found.describe()


def fit_points(obs: LegModel[PointNoise], method: str) -> IdentificationResult:
    """GLS, or gls-robust, of any point observation model (POINT_METHODS)."""
    opts = SolverOptions()
    return robust_fit(obs, opts, RobustOptions()) if method == "gls-robust" else identify(obs, opts)


@dataclass(frozen=True, eq=False)
class PointCampaign:
    """Point data for the one procedure (calib.estimation.pipeline.Campaign): the point
    observation model (with the terms `terms`), GLS or gls-robust, the Cramer-Rao check
    on the result; `noise` the choice's, to check the data with."""

    nominal: Design
    targets: Array
    measurements: PointMeasurements
    model: Model
    noise: PointNoise
    source: str
    frame: str
    terms: TermModel | None
    settings: TermSettings
    assumed_noise: PointNoise = ASSUMED_POINT_NOISE
    exact_fit: str | None = None
    models_terms = True  # UPS legs take the terms: the procedure tests for missing ones

    @property
    def encoders(self) -> Array:
        return self.measurements.encoders

    @cached_property
    def _legs(self) -> LegModel[PointNoise]:
        """The observation model, its inputs and covariates checked (one-line errors)."""
        points = point_observations(
            self.nominal, self.targets, self.measurements, self.model, self.noise, self.frame,
            self.source,
        )  # fmt: skip
        return point_leg_lengths(points) if self.terms is None else point_terms(points, self.terms)

    def guard(self, method: str) -> None:
        check_model(self.model)
        if method not in POINT_METHODS:
            raise CalibError(
                f"method: {method!r} needs full poses (the inverse-kinematic residual); point "
                f"measurements take {' or '.join(POINT_METHODS)}"
            )
        self._legs  # noqa: B018 (the checks of the model's construction)

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[PointNoise, str]:
        return estimated_point_noise(self._legs if rows is None else self._legs.subset(rows))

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
    ) -> PointEstimate | TermEstimate[PointEstimate]:
        if result.targets is None:
            raise CalibError(f"{self.source}: the point identification returned no targets")
        tb = None if result.frames is None else result.frames.base_in_tracker
        estimate = PointEstimate(result.design, tb, result.targets)
        if result.terms is None:
            return estimate
        return TermEstimate(estimate, result.terms.vector())

    def adequacy_at(self, result: IdentificationResult, noise: PointNoise) -> Adequacy | None:
        """GLS gives the test wherever there are residual degrees of freedom."""
        return None

    def data_warnings(self) -> tuple[WarningRecord, ...]:
        return records(WarningCode.STROKE, stroke_warnings(self.nominal, self.encoders))

    def finish(self, result: IdentificationResult, noise: PointNoise) -> IdentificationResult:
        radius = float(np.mean(np.linalg.norm(self.nominal.platform_joints, axis=1)))
        check_determined(result.covariance, parameter_names(self.model), radius, self.source)
        return dataclasses.replace(result, point_noise=noise)
