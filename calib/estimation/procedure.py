"""What `python -m calib identify` does with pose data, shared with the bench's experiments.

The pose campaign of the one procedure (calib.estimation.pipeline): guards on the data
(quaternion order, plausibility against the nominal design, readings outside the
stroke), the noise to weight by (options, else the measurement metadata, else an
assumption that is stated, or estimated from the residuals), the chosen method, then
the procedure's honest uncertainty: the model-adequacy test in every result, a warning
when it fails, parameter std scaled by the a-posteriori variance factor when the noise
was assumed, and a warning for joints that moved implausibly far. The bench calls the
same function, so a recorded run reproduces exactly through the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.gauge import allowed_directions
from calib.estimation.gls_large import LARGE, check_normal_rank, normal_equations
from calib.estimation.honest import TREND_SAMPLE
from calib.estimation.methods import ASSUMED_NOISE, METHODS
from calib.estimation.noise_source import NoiseChoice, NoiseComponents
from calib.estimation.noise_source import resolve_noise as resolve
from calib.estimation.paper import check_distinct_poses
from calib.estimation.pipeline import LegModel, identify_campaign
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import N_FRAME, Estimate, linearise
from calib.estimation.registration import FRAME_PARAMETER_NAMES, closed_form_frames
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import standing_out_warning
from calib.estimation.terms_gls import PoseLegLengths
from calib.estimation.terms_model import TermEstimate
from calib.mechanism.design import Design, Model, chain_size, check_model, parameter_names
from calib.mechanism.frames import Frames, check_frame, platform_in_base
from calib.mechanism.terms import TermSettings
from calib.observations.noise import METADATA_KEY, PoseNoise, check_plausible, noise_from_metadata
from calib.observations.plausibility import (
    check_consistent,
    check_quaternion_order,
    duplicate_warnings,
    exact_fit_warning,
    stroke_warnings,
)
from calib.observations.poses import Measurements
from calib.statistics.adequacy import Adequacy, adequacy_test
from calib.statistics.fisher import whitened_system
from calib.statistics.noise_estimate import estimate_noise
from calib.statistics.rank import check_determined, gauge_fixed_covariance
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]

# What a pose campaign weights by (calib.estimation.noise_source.NoiseChoice).
PoseNoiseChoice = NoiseChoice[PoseNoise]


def _plausible(noise: PoseNoise, m: Measurements, names: Mapping[str, str]) -> None:
    check_plausible(noise, m.positions, m.encoders, names)


# The noise model of a pose tracker, for the one resolution (resolve_noise).
POSE_NOISE = NoiseComponents[PoseNoise, Measurements](
    fields={"--noise-pos": "sigma_position", "--noise-rot": "sigma_rotation",
            "--noise-enc": "sigma_encoder"},
    refused={},
    key=METADATA_KEY,
    read=noise_from_metadata,
    assumed=ASSUMED_NOISE,
    estimate_start=ASSUMED_NOISE,
    # A tracker sigma alone is still the assumed tracker's level; the assumed encoder
    # sigma, 0, claims no level: giving both tracker sigmas is enough.
    level=frozenset({"sigma_position", "sigma_rotation"}),
    remedy="give a positive encoder sigma, or positive position and orientation sigmas (or "
    "use the paper's unweighted method)",
    plausible=_plausible,
)  # fmt: skip


def resolve_noise(
    measurements: Measurements,
    source: str,
    sigma_position: float | None = None,
    sigma_rotation: float | None = None,
    sigma_encoder: float | None = None,
    estimate: bool = False,
    encoder_unit: str = "um",
) -> PoseNoiseChoice:
    """The noise of a pose campaign (calib.estimation.noise_source.resolve_noise), its
    sentences giving the encoder sigma in `encoder_unit` (reported_actuator_unit)."""
    options = (sigma_position, sigma_rotation, sigma_encoder)
    components = dataclasses.replace(POSE_NOISE, encoder_unit=encoder_unit)
    return resolve(components, measurements, measurements.metadata, source, options, estimate)


def _check_choices(model: Model, frame: str, method: str) -> None:
    """The model, frame and method named: known ones (CalibError naming the choices)."""
    check_model(model)
    check_frame(frame)
    if method not in METHODS:
        raise CalibError(f"method: unknown {method!r}; choose from {', '.join(sorted(METHODS))}")


def identify_measurements(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    method: str,
    noise: PoseNoiseChoice,
    source: str = "measurements",
    frame: str = "base",
    settings: TermSettings | None = None,
) -> IdentificationResult:
    """Guard the data, identify with METHODS[method], and report honestly (module doc).

    `frame`: "base" (the poses are the platform frame in the base frame) or "tracker" (a
    target frame in the tracker's own frame: both frames are identified too).
    `settings`: the nominal's reference temperature and load, for the test of unmodelled
    terms (calib.statistics.term_tests).
    """
    campaign = PoseCampaign(nominal, measurements, model, source, frame, settings or TermSettings())
    return identify_campaign(campaign, method, noise)


# Poses the guards and the closed-form start look at (an even sample of larger sets).
GUARD_SAMPLE = 2000


@dataclass(frozen=True, eq=False)
class PoseCampaign:
    """Pose data for the one procedure (calib.estimation.pipeline.Campaign): the guards of
    the module docstring, METHODS[method], the closed-form frames of the tracker frame."""

    nominal: Design
    measurements: Measurements
    model: Model
    source: str
    frame: str
    settings: TermSettings
    assumed_noise: PoseNoise = ASSUMED_NOISE
    models_terms = True  # UPS legs take the terms: the procedure tests for missing ones

    @property
    def encoders(self) -> Array:
        return self.measurements.encoders

    @property
    def exact_fit(self) -> str | None:
        return exact_fit_warning(len(self.measurements), self.model)

    @cached_property
    def frames(self) -> Frames | None:
        """The closed-form frames (tracker frame) from an even sample, else None."""
        if self.frame == "base":
            return None
        return closed_form_frames(
            self.nominal, self.measurements.evenly_spaced(GUARD_SAMPLE), self.source
        )

    def guard(self, method: str) -> None:
        _check_choices(self.model, self.frame, method)
        self.check_data(0)

    def check_data(self, extra: int) -> None:
        """Enough distinct poses for the model and `extra` unknowns per leg, quaternions in
        the expected order, poses consistent with the nominal (CalibError naming the file)."""
        m, source = self.measurements, self.source
        check_distinct_poses(m, chain_size(self.model) + extra, source)
        # The guards judge the data as a whole: an even sample says the same, for less.
        check_quaternion_order(self.nominal, m.evenly_spaced(GUARD_SAMPLE), source)
        check_consistent(self.nominal, m, source, self.frames)

    def _rows(self, rows: NDArray[np.intp] | None) -> Measurements:
        return self.measurements if rows is None else self.measurements.subset(rows)

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[PoseNoise, str]:
        found = estimate_noise(self.nominal, self._rows(rows), self.model, self.frame)
        return found.noise, found.describe()

    def check_weights(self, noise: PoseNoise) -> None:
        check_poses_determine(
            self.nominal, self.measurements, self.model, noise, self.source, self.frames
        )

    def fit(self, method: str, noise: PoseNoise) -> IdentificationResult:
        return METHODS[method](self.nominal, self.measurements, self.model, noise, self.frame)

    def convergence_hint(self, noise: PoseNoise) -> str | None:
        """The pose that stands out at the nominal design (a blunder usually is why)."""
        if len(self.measurements) > TREND_SAMPLE:
            return None
        obs = PoseObservations(
            self.nominal, self.measurements, self.model, noise, tracker=self.frames is not None
        )
        return standing_out_warning(obs, Estimate(self.nominal, self.frames), fitted=False)

    def observations(self, noise: PoseNoise) -> LegModel[PoseNoise]:
        tracker = self.frame == "tracker"
        return PoseLegLengths(self.nominal, self.measurements, self.model, noise, tracker)

    def estimate_of(self, result: IdentificationResult) -> Estimate | TermEstimate[Estimate]:
        return Estimate(result.design, result.frames)

    def adequacy_at(self, result: IdentificationResult, noise: PoseNoise) -> Adequacy | None:
        """The adequacy test of the weighted residuals at a (non-GLS) solution."""
        lin = linearise(result.design, self.measurements, self.model, noise, result.frames)
        if lin.whitened.size <= self.model:
            return None
        return adequacy_test(lin.whitened, self.model)

    def data_warnings(self) -> tuple[WarningRecord, ...]:
        m = self.measurements
        stroke = records(WarningCode.STROKE, stroke_warnings(self.nominal, m.encoders))
        return (*stroke, *records(WarningCode.DUPLICATE_ROWS, duplicate_warnings(m)))

    def finish(self, result: IdentificationResult, noise: PoseNoise) -> IdentificationResult:
        return result


def check_poses_determine(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    source: str,
    frames: Frames | None = None,
) -> None:
    """Raise IdentifiabilityError unless the poses determine every parameter direction.

    Exactly lost directions are named by the rank check; directions whose Cramer-Rao std at
    the nominal design exceeds DETERMINED_FRACTION of the platform radius (e.g.
    translation-only poses with tracker jitter) by check_determined. With `frames` (the
    closed-form registration) the gauge-fixed parameters are checked.
    """
    check_distinct_poses(measurements, chain_size(model), source)
    names = parameter_names(model)
    radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
    if len(measurements) >= LARGE:
        # Many poses: the information accumulated in chunks, not the stacked Jacobian.
        U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
        N = normal_equations(nominal, frames, measurements, model, noise, U)[0]
        check_normal_rank(N, names + (FRAME_PARAMETER_NAMES if frames else ()), source, U)
        inv = np.asarray(np.linalg.inv(N), dtype=np.float64)
        cov = inv if U is None else U @ inv @ U.T
        check_determined(cov[:model, :model], names, radius, source)
        return
    p, R = measurements.positions, measurements.rotations
    if frames is not None:
        p, R = platform_in_base(frames, p, R)
    W = whitened_system(nominal, p, R, noise, model, frames)
    U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
    every = names + (FRAME_PARAMETER_NAMES if frames else ())
    cov = gauge_fixed_covariance(W, every, source, U)[0]
    check_determined(cov[:model, :model], names, radius, source)
