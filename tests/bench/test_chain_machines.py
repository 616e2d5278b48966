"""The bench's PUS and RSS machines: hidden errors, settling, fidelity to the true chains."""

from __future__ import annotations

import numpy as np
import pytest

from bench.sim.chain_fidelity import chain_residuals, fk_pose_errors
from bench.sim.chain_real import ChainErrors, ChainPlatform
from bench.sim.chain_session import ChainSession
from bench.sim.fidelity import predicted_gaps
from bench.sim.real import PointTargets
from calib.errors import WorkspaceError
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix, rotvec_to_matrix
from mjcf.options import ModelOptions
from tests.chain_sets import chain_poses, nominal_sets

SETS = nominal_sets()
KINDS = ["pus", "rss", "pus-micro", "rss-micro", "pus-large", "rss-large"]


def _platform(name: str, seed: int = 2) -> ChainPlatform:
    nominal = SETS[name]
    assert isinstance(nominal, PusChains | RssChains)
    size = float(np.max(np.linalg.norm(nominal.platform_joints, axis=1)))
    # Errors of 1/300 of the size (1 mm on the 0.3 m platform), 1 mrad, scales 1e-3.
    errors = ChainErrors(size / 300, 1e-3, size / 300, 1e-3, 1e-3)
    return ChainPlatform.from_seed(nominal, seed, errors)


@pytest.mark.parametrize("name", ["pus", "rss"])
def test_every_chain_parameter_carries_a_seeded_error(name: str) -> None:
    platform = _platform(name)
    nominal, true = platform.nominal, platform.true
    delta = true.theta_in_chart(nominal) - nominal.to_theta()  # type: ignore[arg-type]
    assert np.all(np.abs(delta) > 1e-9), np.array(true.parameter_names())[np.abs(delta) <= 1e-9]
    np.testing.assert_array_equal(_platform(name).true.to_theta(), true.to_theta())
    assert not np.array_equal(_platform(name, 3).true.to_theta(), true.to_theta())


@pytest.mark.parametrize("name", KINDS)
def test_settled_poses_are_the_true_forward_kinematics(name: str) -> None:
    """Fidelity bar of the bench: <= 1e-12 m, and 1e-12 rad or the settle tolerance (1e-13
    m) over the platform radius when larger (7e-12 rad on the 15 mm platform); loop gaps
    closed to the settle tolerance."""
    platform = _platform(name)
    session = ChainSession(platform)
    p, R = chain_poses(platform.nominal, 24, np.random.default_rng(9))
    commands = session.nominal_commands(p, matrix_to_quat(R))
    settled = session.settle(commands)
    size = float(np.max(np.linalg.norm(platform.nominal.platform_joints, axis=1)))
    err = fk_pose_errors(platform.true, settled)
    assert np.abs(err[:, :3]).max() <= 1e-12
    assert np.abs(err[:, 3:]).max() <= 1e-12 * max(1.0, 0.1 / size)
    assert settled.loop_gap.max() <= session.criterion.position_tol
    assert np.abs(chain_residuals(platform.true, settled)).max() <= 1e-12
    # The encoders read the actuator (m or rad) where the servo brought it.
    np.testing.assert_allclose(settled.encoders, commands, rtol=0, atol=1e-12)
    # The hidden errors move the platform away from the pose the nominal commanded.
    assert np.abs(settled.positions - p).max() > 1e-3 * size / 300


def test_commands_outside_the_stroke_name_pose_leg_and_unit() -> None:
    session = ChainSession(_platform("rss"))
    q = np.zeros((2, 6))
    q[1, 2] = 1.0
    with pytest.raises(WorkspaceError, match=r"pose index 1: leg 3 needs q = 1 rad, outside"):
        session.settle(q)


@pytest.mark.parametrize("name", ["pus", "rss"])
def test_sequential_moves_settle_where_moves_from_home_do(name: str) -> None:
    """Along a path (each pose from the last) the machine settles at the same poses: the
    settled pose depends on the command only (gravity off), to the settle tolerance."""
    platform = _platform(name)
    session = ChainSession(platform)
    p, R = chain_poses(platform.nominal, 6, np.random.default_rng(10))
    commands = session.nominal_commands(p, matrix_to_quat(R))
    home = session.settle(commands)
    path = session.settle(commands, start="sequential")
    assert np.abs(path.positions - home.positions).max() <= 1e-12
    assert np.abs(fk_pose_errors(platform.true, path)).max() <= 1e-12


@pytest.mark.parametrize("name", ["pus", "rss"])
def test_gravity_sag_is_the_loops_compliance(name: str) -> None:
    """Gravity on, each loop holds the load with the gap its soft connect's compliance
    predicts (bench.sim.fidelity.predicted_gaps): the chain residual is that gap, not more
    (the rod is rigid, only the connect gives), and it is there (nanometres)."""
    platform = _platform(name)
    session = ChainSession(platform, ModelOptions(gravity=True))
    p, R = chain_poses(platform.nominal, 8, np.random.default_rng(12))
    settled = session.settle(session.nominal_commands(p, matrix_to_quat(R)))
    residual = np.abs(chain_residuals(platform.true, settled))
    gap = predicted_gaps(session, settled)
    assert np.all(residual <= gap * (1 + 1e-2) + 1e-14)
    assert residual.max() > 1e-10


@pytest.mark.parametrize("name", ["pus", "rss"])
def test_trackers_in_their_own_frame_read_what_the_frames_imply(name: str) -> None:
    """A pose tracker standing in the room reads T_tb T_bp T_pm; a point tracker its
    reflectors R_tb (p + R c_k) + p_tb, as on a UPS machine (bench.sim.session)."""
    nominal = SETS[name]
    assert isinstance(nominal, PusChains | RssChains)
    frames = Frames(
        Transform(np.array([0.4, -2.0, 0.3]), rotvec_to_matrix(np.array([0.3, -1.2, 2.0]))),
        Transform(np.array([0.05, 0.02, 0.04]), rotvec_to_matrix(np.array([-0.5, 0.2, 0.1]))),
    )
    reflectors = np.array([[0.1, 0.05, 0.02], [-0.08, 0.12, 0.03]])
    for targets in (None, PointTargets(reflectors, reflectors)):
        platform = ChainPlatform.from_seed(nominal, 2, None, frames, targets)
        session = ChainSession(platform)
        assert session.frame == "tracker"
        p, R = chain_poses(nominal, 5, np.random.default_rng(13))
        s = session.settle(session.nominal_commands(p, matrix_to_quat(R)))
        R_bp = quat_to_matrix(s.quaternions)
        p_tm, R_tm = platform_in_tracker(frames, s.positions, R_bp)
        assert np.max(np.abs(s.measured_positions - p_tm)) <= 1e-12
        q_tm = matrix_to_quat(R_tm)
        sign = np.sign(np.sum(q_tm * s.measured_quaternions, axis=1))
        assert np.max(np.abs(s.measured_quaternions - sign[:, None] * q_tm)) <= 1e-12
        if targets is not None:
            tb = frames.base_in_tracker
            points = (s.positions[:, None] + reflectors @ R_bp.transpose(0, 2, 1)) @ tb.rotation.T
            assert np.max(np.abs(s.measured_points - (points + tb.position))) <= 1e-12
