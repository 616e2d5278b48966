"""GLS of pose data with the non-geometric terms: the pose observation model extended by
the terms (calib.estimation.terms_model) through the one core (calib.estimation.core).

Unknowns x = [theta (model), term coefficients (6 per term: thermal, backlash,
compliance), frames (12, tracker frame)].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.estimation.core import Fit, finish, solve
from calib.estimation.observation import Linearised
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import Estimate, Linearisation, base_poses, linearise
from calib.estimation.registration import FRAME_PARAMETER_NAMES
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import RobustOptions, robust_fit
from calib.estimation.terms_model import (
    TermEstimate,
    TermLinearisation,
    TermModel,
    TermObservations,
    term_jacobian,
    term_lengths,
)
from calib.mechanism.design import Design, Model, chain_size, parameter_names
from calib.mechanism.frames import Frames
from calib.mechanism.terms import (
    Covariates,
    Load,
    covariate_matrix,
    leg_forces,
    term_parameter_names,
)
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.noise_estimate import START, NoiseEstimate, estimate_model_noise
from calib.statistics.rank import gauge_fixed_covariance

Array = NDArray[np.float64]
__all__ = [
    "TermLinearisation",
    "TermModel",
    "covariates_at",
    "estimate_noise_terms",
    "identify_gls_terms",
    "identify_robust_terms",
    "linearise_terms",
    "pose_terms",
    "term_bound",
    "term_jacobian",
    "term_lengths",
    "unknown_names",
]


@dataclass(frozen=True, eq=False)
class PoseLegLengths(PoseObservations):
    """Pose data whose legs take an additive length (calib.estimation.terms_model's base):
    the residual gains it (dr/dL the identity); `leg_offset` the e (n, 6) [m] of its own
    linearisations (the per-leg trend test's; the estimators pass theirs)."""

    leg_offset: Array | None = None
    poses_follow_lengths = False  # the poses are measured, not implied by the legs

    @property
    def covariates(self) -> Covariates | None:
        return self.measurements.covariates

    def linearise(
        self,
        estimate: Estimate,
        previous: Linearised | None = None,
        leg_offset: Array | None = None,
    ) -> Linearisation:
        e = self.leg_offset if leg_offset is None else leg_offset
        return linearise(
            estimate.design, self.measurements, self.model, self.noise, estimate.frames, e
        )

    def covariate_poses(self, estimate: Estimate, lin: Linearised | None) -> tuple[Array, Array]:
        """The platform poses (n, 3), (n, 3, 3) in the base frame at `estimate`."""
        return base_poses(self.measurements, estimate.frames)

    def load_forces(
        self, estimate: Estimate, lin: Linearised | None, mass: Array, load: Load
    ) -> Array:
        """The leg forces (n, 6) [N] of the pose masses (n,) [kg] at the covariate poses."""
        return leg_forces(estimate.design, *self.covariate_poses(estimate, lin), mass, load)

    def leg_jacobian(self, estimate: Estimate, lin: Linearised) -> None:
        """dr/dL: the identity (None)."""
        return None

    def check_poses(self, extra: int = 0) -> None:
        check_distinct_poses(self.measurements, chain_size(self.model) + extra, self.source)

    def trends(
        self, estimate: Estimate, alpha: float, leg_offset: Array | None = None
    ) -> tuple[str, ...]:
        obs = self if leg_offset is None else dataclasses.replace(self, leg_offset=leg_offset)
        return PoseObservations.trends(obs, estimate, alpha)


def pose_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    tracker: bool,
    source: str = "measurements",
) -> TermObservations[Estimate, PoseNoise]:
    """The pose observation model (calib.estimation.pose_model) extended by the terms."""
    what = "measurements (GLS with terms)"
    return TermObservations(PoseLegLengths(nominal, m, model, noise, tracker, source, what), tm)


def covariates_at(design: Design, m: Measurements, frames: Frames | None, tm: TermModel) -> Array:
    """Z (n, 6, terms) at the poses the measurements imply with this geometry and frames."""
    p, R = base_poses(m, frames)
    return covariate_matrix(tm.terms, m.covariates, tm.settings, design, p, R)


def linearise_terms(
    design: Design,
    coefficients: Array,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    frames: Frames | None,
    tm: TermModel,
) -> TermLinearisation:
    """The extended pose problem at (design, coefficients, frames)."""
    obs = pose_terms(design, m, model, noise, tm, frames is not None)
    return obs.linearise(TermEstimate(Estimate(design, frames), coefficients))


def unknown_names(model: Model, tm: TermModel, frames: bool) -> tuple[str, ...]:
    """theta's names, the coefficients', then the frame increments'."""
    return (
        parameter_names(model)
        + term_parameter_names(tm.terms)
        + (FRAME_PARAMETER_NAMES if frames else ())
    )


def identify_gls_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None = None,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """GLS of theta, the term coefficients and (from the registered `frames`) the frames."""
    noise.require_weighting()
    obs = pose_terms(nominal, m, model, noise, tm, frames is not None)
    start = TermEstimate(Estimate(nominal, frames), np.zeros(tm.size))
    found = solve(obs, options or SolverOptions(), start=start)
    return finish(obs, found.estimate, Fit("gls", found.status, found.trace), found.lin)


def identify_robust_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None = None,
    options: SolverOptions | None = None,
    robust: RobustOptions | None = None,
) -> IdentificationResult:
    """gls-robust (calib.estimation.robust) of theta, the terms and (tracker frame, when
    `frames` are given) the frames."""
    noise.require_weighting()
    obs = pose_terms(nominal, m, model, noise, tm, frames is not None)
    return robust_fit(obs, options or SolverOptions(), robust or RobustOptions())


def estimate_noise_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    frames: Frames | None,
    tm: TermModel,
    options: SolverOptions | None = None,
) -> NoiseEstimate:
    """`--noise estimate` with the terms: REML of the extended model's variance components
    (calib.statistics.noise_estimate); tracker frame when `frames` are given."""
    obs = pose_terms(nominal, m, model, START, tm, frames is not None)
    sigma = np.array([START.sigma_position, START.sigma_rotation, START.sigma_encoder])
    return NoiseEstimate(*estimate_model_noise(obs, sigma, options))


def term_bound(
    truth: Design,
    coefficients: Array,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None,
    nominal: Design,
) -> Array:
    """The Cramer-Rao bound (P, P) of theta, the coefficients and (gauge-fixed) the frames
    at the truth, for the noise-free measurements `m` of a campaign [SI^2]."""
    obs = pose_terms(nominal, m, model, noise, tm, frames is not None)
    lin = obs.linearise(TermEstimate(Estimate(truth, frames), coefficients))
    A = lin.whitened_jacobian.reshape(-1, len(obs.names))
    return gauge_fixed_covariance(A, obs.names, "bound", obs.gauge_basis())[0]
