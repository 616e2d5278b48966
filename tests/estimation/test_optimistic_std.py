"""The warning that the first-order std are optimistic (calib.estimation.nonlinearity):
silent where the linearised std hold, loud where a Monte Carlo shows the errors exceed
them (a 6-RSS machine on a small pose set: weak motor axes, second-order effects)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

import calib
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.estimation.core import identify
from calib.estimation.nonlinearity import FIRST, bootstrap_spread
from calib.estimation.paper import SolverOptions
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode
from tests.chain_sets import chain_poses, perturbed


def _noisy(true: ChainSet, noise: PoseNoise, rng: np.random.Generator) -> Measurements:
    """60 poses the true chains reach (+-7 % of the size), measured with `noise`."""
    p, R = chain_poses(true, 60, rng)
    q = true.inverse_kinematics(p, R)
    p_meas = p + rng.normal(0.0, noise.sigma_position, p.shape)
    R_meas = rotvec_to_matrix(rng.normal(0.0, noise.sigma_rotation, p.shape)) @ R
    q_meas = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return Measurements(p_meas, matrix_to_quat(R_meas), q_meas)


def _noise(sigma: float) -> PoseNoise:
    return PoseNoise(sigma, 5 * sigma, 0.1 * sigma)


def test_the_bootstrap_is_chi_square_where_the_model_is_linear() -> None:
    """A UPS machine at 1 um: linear far beyond the noise, so the replicates' Mahalanobis
    norms are chi-square(p) each and the first replicates (no more drawn) sum to a
    chi-square(FIRST p) value (two-sided 1e-3)."""
    nominal = UpsChains(default_design(), 48)
    noise = _noise(1e-6)
    obs = ChainObservations(
        nominal, _noisy(perturbed(nominal, 4), noise, np.random.default_rng(5)), noise
    )
    result = identify(obs, SolverOptions())
    spread = bootstrap_spread(obs, ChainEstimate(chains_of(result.design, 48)))
    assert spread.replicates == FIRST and spread.failed == 0
    dof = FIRST * 48
    total = spread.variance_ratio * dof
    assert chi2.ppf(5e-4, dof) <= total <= chi2.ppf(1 - 5e-4, dof), spread.variance_ratio


def _rss_monte_carlo(sigma: float, trials: int) -> float:
    """Sum over seeded trials of the errors' squared Mahalanobis norms in the reported
    covariance (chi-square(trials P) if the std hold)."""
    nominal = RssChains(rss_design())
    true = perturbed(nominal, 3)
    total = 0.0
    for k in range(trials):
        m = _noisy(true, _noise(sigma), np.random.default_rng([7, k]))
        result = identify(ChainObservations(nominal, m, _noise(sigma)), SolverOptions())
        found = chains_of(result.design, 66)
        error = found.theta_in_chart(nominal) - true.theta_in_chart(nominal)  # type: ignore[attr-defined]
        total += float(error @ np.linalg.solve(result.covariance, error))
    return total


def _optimistic(sigma: float, seed: int) -> list[str]:
    """The std-optimistic warnings of `calib.identify` on one RSS campaign at `sigma`."""
    nominal = RssChains(rss_design())
    m = _noisy(perturbed(nominal, 3), _noise(sigma), np.random.default_rng([7, seed]))
    given = calib.Noise(sigma, 5 * sigma, 0.1 * sigma)
    found = calib.identify(nominal.design, m, model=66, noise=given)
    return [w.message for w in found.warnings if w.code is WarningCode.STD_OPTIMISTIC]


@pytest.mark.slow
def test_optimistic_std_are_flagged_where_the_monte_carlo_finds_them() -> None:
    """At 2 um / 10 urad on +-7 % poses the RSS errors exceed the reported std (the
    Monte Carlo's chi-square sum beyond its 1e-3 quantile), and every campaign warns; at
    0.2 um the std hold (the Monte Carlo of test_chain_identification) and none warns."""
    trials = 8
    assert _rss_monte_carlo(2e-6, trials) > chi2.ppf(1 - 1e-3, trials * 66)
    for seed in range(3):
        loud = _optimistic(2e-6, seed)
        assert len(loud) == 1 and "the std are optimistic" in loud[0], loud
        assert not _optimistic(2e-7, seed)
