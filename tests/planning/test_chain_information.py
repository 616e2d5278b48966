"""Planning information of PUS and RSS machines: blocks, candidates, the exchange on them."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.mechanism.chains.interface import outside_stroke
from calib.observations.noise import PoseNoise
from calib.planning.chain_information import (
    chain_candidates,
    chain_information_blocks,
    chain_measurements,
)
from calib.planning.exchange import criterion_value, exchange_design
from calib.statistics.fisher import gauge_fixed_bound
from tests.chain_sets import nominal_sets

KINDS = ("pus", "rss")
NOISE = PoseNoise(10e-6, 50e-6, 1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_candidates_are_reachable_inside_the_box_and_stroke(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = chain_candidates(chains, 50, 0.05, 0.1, np.random.default_rng(1))
    assert len(poses) == 50
    q = chains.inverse_kinematics(poses.positions, poses.rotations)
    assert np.all(np.isfinite(q))
    assert not outside_stroke(chains.stroke, q).any()


@pytest.mark.parametrize("kind", KINDS)
def test_blocks_sum_to_the_information_the_bound_inverts(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = chain_candidates(chains, 40, 0.05, 0.1, np.random.default_rng(2))
    B = chain_information_blocks(chains, poses, NOISE)
    assert B.shape == (40, 6, chains.model)
    flat = B.reshape(-1, chains.model)
    obs = ChainObservations(chains, chain_measurements(chains, poses), NOISE)
    bound = gauge_fixed_bound(obs, ChainEstimate(chains))
    # The same whitened rows: F times the bound is I up to round-off times the condition
    # number of F (~4e7 here), compared in units scaled by F's diagonal.
    F = flat.T @ flat
    d = np.sqrt(np.diag(F))
    product = (F @ bound) * (d[:, None] / d[None, :])
    assert np.max(np.abs(product - np.eye(chains.model))) < 1e-6


@pytest.mark.parametrize("kind", KINDS)
def test_the_exchange_beats_random_pose_sets_on_its_criterion(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = chain_candidates(chains, 200, 0.05, 0.1, np.random.default_rng(3))
    B = chain_information_blocks(chains, poses, NOISE)
    size = 20
    plan = exchange_design(B, size, "d", np.random.default_rng(4))
    rng = np.random.default_rng(5)
    random_sets = [
        criterion_value(B, np.sort(rng.choice(len(poses), size, replace=False)), "d")
        for _ in range(30)
    ]
    assert plan.indices.shape == (size,)
    assert plan.criterion < min(random_sets)


def test_a_box_the_machine_cannot_reach_is_refused_naming_it() -> None:
    chains = nominal_sets()["rss"]
    with pytest.raises(InputError, match=r"candidates: only 0 of .* reachable by the RSS"):
        chain_candidates(chains, 10, 10.0, 0.0, np.random.default_rng(0))
