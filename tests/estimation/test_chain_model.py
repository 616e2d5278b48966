"""The chain observation model's bookkeeping: the base frame's regauge reuses the
problem only when it was computed at the very estimate, from the very data."""

from __future__ import annotations

import numpy as np

from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from tests.chain_sets import chain_poses, perturbed


def _observations() -> tuple[ChainObservations, ChainEstimate]:
    nominal = RssChains(rss_design())
    truth = perturbed(nominal, 5)
    p, R = chain_poses(truth, 20, np.random.default_rng(5))
    m = Measurements(p, matrix_to_quat(R), truth.inverse_kinematics(p, R))
    obs = ChainObservations(nominal, m, PoseNoise(10e-6, 50e-6, 10e-6))
    return obs, ChainEstimate(perturbed(nominal, 6))


def test_base_frame_regauge_reuses_the_problem_at_the_estimate() -> None:
    obs, estimate = _observations()
    lin = obs.linearise(estimate)
    moved, again = obs.regauge(estimate, lin)
    assert moved is estimate and again is lin


def test_base_frame_regauge_recomputes_a_problem_from_elsewhere() -> None:
    obs, estimate = _observations()
    # Equal parameters in another chain set, and the data of another campaign object:
    # only identity proves the problem is this one.
    twin = ChainEstimate(estimate.chains.with_theta(estimate.chains.to_theta()))
    other = ChainObservations(obs.reference, Measurements(
        obs.measurements.positions, obs.measurements.quaternions, obs.measurements.encoders
    ), obs.noise)  # fmt: skip
    for lin in (obs.linearise(twin), other.linearise(estimate), obs.linearise(obs.start())):
        moved, again = obs.regauge(estimate, lin)
        assert moved is estimate and again is not lin
        np.testing.assert_array_equal(again.residuals, obs.linearise(estimate).residuals)
