"""Planning information of PUS and RSS machines: candidates, blocks (base and tracker
frame), the pose sensitivity, the exchange on them."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import WorkspaceError
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet, outside_stroke
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.observations.noise import PoseNoise
from calib.planning.candidates import CandidateLimits, PoseBox, PoseSet, sample_box
from calib.planning.chain_information import (
    chain_full_blocks,
    chain_information_blocks,
    chain_measurements,
    chain_sensitivity,
    chain_space,
)
from calib.planning.exchange import criterion_value, exchange_design
from calib.planning.information import information_blocks, information_space, pose_sensitivity
from calib.statistics.fisher import gauge_fixed_bound
from tests.chain_sets import nominal_sets

KINDS = ("pus", "rss")
NOISE = PoseNoise(10e-6, 50e-6, 1e-6)
BOX = PoseBox(0.06, 0.15)


def _poses(chains: ChainSet, n: int, seed: int) -> PoseSet:
    return sample_box(chains, BOX, CandidateLimits(), n, np.random.default_rng(seed))


@pytest.mark.parametrize("kind", KINDS)
def test_candidates_are_inside_the_stroke_margins(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = _poses(chains, 50, 1)
    q = chains.inverse_kinematics(poses.positions, poses.rotations)
    assert chains.stroke is not None
    lo, hi = chains.stroke
    margin = CandidateLimits().stroke_margin * (hi - lo)
    assert np.all(q >= lo + margin) and np.all(q <= hi - margin)
    assert not outside_stroke(chains.stroke, q).any()


@pytest.mark.parametrize(("kind", "frame"), [(k, f) for k in KINDS for f in ("base", "tracker")])
def test_blocks_sum_to_the_information_the_bound_inverts(kind: str, frame: str) -> None:
    chains = nominal_sets()[kind]
    poses = _poses(chains, 40, 2)
    space = chain_space(chains, NOISE, frame)
    B = chain_information_blocks(space, poses)
    assert B.shape == (40, 6, space.size)
    flat = B.reshape(-1, space.size)
    F = flat.T @ flat
    tracker = frame == "tracker"
    data = chain_measurements(chains, poses, space.frames)
    obs = ChainObservations(chains, data, NOISE, tracker=tracker)
    bound = gauge_fixed_bound(obs, ChainEstimate(chains, space.frames))
    U = space.basis
    # The planner's U F^-1 U^T (its theta block) is the identification's gauge-fixed
    # bound: equal to round-off times the condition number of F, relative to its diagonal.
    m = chains.model
    mine = (U @ np.linalg.inv(F) @ U.T)[:m, :m]
    d = np.sqrt(np.diag(bound))
    assert np.max(np.abs(mine - bound) / np.outer(d, d)) < 1e-6


@pytest.mark.parametrize("kind", KINDS)
def test_tracker_frame_information_has_rank_p_minus_the_twelve_gauge_directions(
    kind: str,
) -> None:
    chains = nominal_sets()[kind]
    space = chain_space(chains, NOISE, "tracker")
    full = chain_full_blocks(space, _poses(chains, 40, 3)).reshape(-1, chains.model + 12)
    s = np.linalg.svd(full, compute_uv=False)
    P = chains.model + 12
    rank = int(np.sum(s > 1e-9 * s[0]))
    assert rank == P - 12 == space.size
    # The twelve lost directions are the gauge's: U spans the rest.
    reduced = np.linalg.svd(full @ space.basis, compute_uv=False)
    assert reduced[-1] / reduced[0] > 1e-8


@pytest.mark.parametrize("kind", KINDS)
def test_pose_sensitivity_is_the_fk_change_per_parameter_step(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = _poses(chains, 3, 4)
    S = chain_sensitivity(chain_space(chains, NOISE), poses)
    q = chains.inverse_kinematics(poses.positions, poses.rotations)
    h = 1e-7
    for k in (0, 5, 7, chains.model - 1):  # a joint, a base point, a direction, a length
        theta = chains.to_theta()
        theta[k] += h
        moved = forward_kinematics(chains.with_theta(theta), q, poses.positions, poses.rotations)
        moved.raise_on_failure()
        dp = (moved.positions - poses.positions) / h
        dR = moved.rotations @ np.swapaxes(poses.rotations, 1, 2)
        dphi = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                         dR[:, 1, 0] - dR[:, 0, 1]], axis=1) / (2 * h)  # fmt: skip
        np.testing.assert_allclose(S[:, :3, k], dp, rtol=0, atol=1e-5 * np.abs(S[:, :3]).max())
        np.testing.assert_allclose(S[:, 3:, k], dphi, rtol=0, atol=1e-5 * np.abs(S[:, 3:]).max())


def test_ups_chains_give_the_ups_planners_blocks_and_sensitivity() -> None:
    """The chain observation model of UPS chains is the UPS model: the same blocks and
    pose sensitivities from the two paths (no twin that could drift apart)."""
    design = default_design()
    chains = UpsChains(design, 42)
    poses = sample_box(design, PoseBox(0.05, 0.1), CandidateLimits(), 10, np.random.default_rng(5))
    mine = chain_space(chains, NOISE)
    theirs = information_space(design, NOISE, 42, "base")
    B = chain_information_blocks(mine, poses)
    np.testing.assert_allclose(
        B, information_blocks(theirs, poses), rtol=0, atol=1e-9 * np.abs(B).max()
    )
    S, S_ups = chain_sensitivity(mine, poses), pose_sensitivity(theirs, poses)
    np.testing.assert_allclose(S, S_ups, rtol=0, atol=1e-9 * np.abs(S_ups).max())


@pytest.mark.parametrize("kind", KINDS)
def test_the_exchange_beats_random_pose_sets_on_its_criterion(kind: str) -> None:
    chains = nominal_sets()[kind]
    poses = _poses(chains, 200, 6)
    B = chain_information_blocks(chain_space(chains, NOISE), poses)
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
    with pytest.raises(WorkspaceError, match=r"box translation \+-1e\+04 mm.*only 0 of"):
        sample_box(chains, PoseBox(10.0, 0.1), CandidateLimits(), 10, np.random.default_rng(0))


def test_the_figures_columns_are_the_lengths_and_the_drive_scales() -> None:
    """rms parameter std over the lengths [m], scale std over the s_i; the directions and
    angles [rad] in neither (they show in the weakest directions)."""
    pus, rss = nominal_sets()["pus"], nominal_sets()["rss"]  # PUS 60, RSS 66
    for chains, lengths, scales in ((pus, 42, 6), (rss, 48, 0)):
        space = chain_space(chains, NOISE)
        names = chains.parameter_names()
        assert len(space.length_columns) == lengths and len(space.scale_columns) == scales
        assert all(names[k].startswith("s_") for k in space.scale_columns)
        picked = {names[k][0] for k in space.length_columns}
        assert picked == ({"a", "b", "l"} if chains is pus else {"a", "b", "l", "r"})
