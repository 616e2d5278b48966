"""The PUS / RSS recording: joint, axis and platform-joint error arrows read back with their
magnification, the machine drawn at each pose, and the chain accuracy map's std against
finite differences of FK."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.measure.campaign import sample_poses
from bench.recording import magnification
from bench.recording.accuracy import chain_workspace_accuracy
from bench.recording.chain_scene import AXIS_LENGTH, ChainRecorder, base_axes, base_points
from bench.recording.recorder import JOINT_ARROW_LENGTH
from calib.mechanism.chains.fk import forward_kinematics, home_pose
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import pose_error
from tests.rrd_read import rrd_column


def _machines(kind: str) -> dict[str, ChainSet]:
    """nominal, true (mm and mrad errors) and identified (um errors) chains."""
    rng = np.random.default_rng(5)
    nominal: ChainSet = (
        PusChains(default_pus_design(), 54) if kind == "pus" else RssChains(rss_design(), 66)
    )
    theta = nominal.to_theta()
    true = nominal.with_theta(theta + rng.normal(0.0, 1e-3, theta.size))
    identified = true.with_theta(true.to_theta() + rng.normal(0.0, 1e-6, theta.size))
    return {"nominal": nominal, "true": true, "identified": identified}


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_error_arrows_read_back_magnified(kind: str, tmp_path: Path) -> None:
    chains = _machines(kind)
    path = tmp_path / "chains.rrd"
    with ChainRecorder(path) as rec:
        rec.log_chains(chains)
        layout = rec.layout
    p, R = home_pose(chains["true"])
    factors = []
    for (start, end), entity in (
        (("nominal", "true"), "errors"),
        (("true", "identified"), "errors_remaining"),
    ):
        a, b = chains[start], chains[end]
        moves = {
            f"/world/base/{entity}/joints": (base_points(a), base_points(b) - base_points(a)),
            f"/world/base/{entity}/axes": (
                base_points(a) + AXIS_LENGTH * base_axes(a),
                AXIS_LENGTH * (base_axes(b) - base_axes(a)),
            ),
            f"/world/platform/{entity}/joints": (
                a.platform_joints @ R.T + p,
                (b.platform_joints - a.platform_joints) @ R.T,
            ),
        }
        factor = magnification(
            np.concatenate([d for _, d in moves.values()]), JOINT_ARROW_LENGTH, (1.0, 2.0, 5.0)
        )
        factors.append(factor)
        for name, (origins, delta) in moves.items():
            (drawn_origins,) = rrd_column(path, name, "Arrows3D:origins")
            (vectors,) = rrd_column(path, name, "Arrows3D:vectors")
            # Rerun stores float32: 1e-7 relative of a metre-scale scene.
            np.testing.assert_allclose(np.asarray(drawn_origins), origins, atol=1e-6)
            np.testing.assert_allclose(np.asarray(vectors), factor * delta, atol=1e-6)
        # The largest arrow is on the 1-2-5 series below JOINT_ARROW_LENGTH.
        longest = factor * max(float(np.max(np.linalg.norm(d, axis=1))) for _, d in moves.values())
        assert JOINT_ARROW_LENGTH / 2.5 < longest <= JOINT_ARROW_LENGTH
    assert (layout.hidden_factor, layout.remaining_factor) == tuple(factors)
    assert layout.scene_title is not None
    assert f"x{factors[0]:g} nominal→true" in layout.scene_title
    assert f"x{factors[1]:g} true→identified" in layout.scene_title
    for name in ("nominal", "true", "identified"):
        (joints,) = rrd_column(path, f"/world/platform/joints/{name}", "Points3D:positions")
        np.testing.assert_allclose(
            np.asarray(joints), chains[name].platform_joints @ R.T + p, atol=1e-6
        )


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_chain_accuracy_map_matches_finite_differences_of_fk(kind: str) -> None:
    chains = _machines(kind)["identified"]
    k = chains.model
    # A covariance of one parameter k0 (variance 1): the std is |dx/dtheta_k0|.
    for k0 in (0, k // 2, k - 1):
        C = np.zeros((k, k))
        C[k0, k0] = 1.0
        p, position, orientation = chain_workspace_accuracy(chains, C, 0.02, per_axis=3)
        assert p.shape == (27, 3)  # every grid point of a small box is reachable
        R0 = np.broadcast_to(home_pose(chains)[1], (p.shape[0], 3, 3))
        q = chains.inverse_kinematics(p, R0)
        h = 1e-6
        theta = chains.to_theta()
        moved = []
        for sign in (1.0, -1.0):
            step = theta.copy()
            step[k0] += sign * h
            fk = forward_kinematics(chains.with_theta(step), q, p, R0).raise_on_failure()
            moved.append(pose_error(fk.positions, fk.rotations, p, R0))
        dx = (moved[0] - moved[1]) / (2 * h)
        # Central differences: O(h^2) truncation, FK converged to ~1e-13 m over 2h.
        np.testing.assert_allclose(position, np.linalg.norm(dx[:, :3], axis=1), atol=1e-6)
        np.testing.assert_allclose(orientation, np.linalg.norm(dx[:, 3:], axis=1), atol=1e-6)


def test_chain_accuracy_map_refuses_a_covariance_of_another_size() -> None:
    chains = _machines("pus")["nominal"]
    with pytest.raises(ValueError, match=r"covariance: expected \(54, 54\)"):
        chain_workspace_accuracy(chains, np.eye(60), 0.02)


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_each_pose_draws_rods_of_the_machine_and_its_carriages_or_cranks(
    kind: str, tmp_path: Path
) -> None:
    chains = _machines(kind)["true"]
    p, R = sample_poses(chains, 5, np.random.default_rng(3))
    q = chains.inverse_kinematics(p, R)
    path = tmp_path / "poses.rrd"
    with ChainRecorder(path) as rec:
        rec.log_chain_poses(10, chains, p, R, q)
        rows = rec.close().rows
    assert rows["/world/legs"] == 5
    assert rows["/world/platform_at_pose"] == 5 + 1  # the static style row, then 5
    rods = np.asarray(rrd_column(path, "/world/legs", "LineStrips3D:strips"), dtype=float)
    assert rods.shape == (5, 6, 2, 3)
    # Each drawn rod is the machine's rod at that pose: from the base-side joint at q to
    # the platform joint, of the rod's length (float32: 1e-7 of a metre).
    np.testing.assert_allclose(rods[:, :, 0], chains.base_side_joints(q), atol=1e-6)
    lengths = np.linalg.norm(rods[:, :, 1] - rods[:, :, 0], axis=2)
    np.testing.assert_allclose(lengths, chains.rod_lengths(q), atol=1e-6)
    if isinstance(chains, RssChains):
        cranks = np.asarray(rrd_column(path, "/world/cranks", "LineStrips3D:strips"))
        assert cranks.shape == (5, 6, 2, 3)
        np.testing.assert_allclose(
            np.linalg.norm(cranks[:, :, 1] - cranks[:, :, 0], axis=2),
            np.broadcast_to(chains.design.crank_lengths, (5, 6)), atol=1e-6,
        )  # fmt: skip
    else:
        carriages = np.asarray(rrd_column(path, "/world/carriages", "Points3D:positions"))
        np.testing.assert_allclose(carriages, chains.base_side_joints(q), atol=1e-6)
