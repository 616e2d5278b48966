"""The bench as a real machine: leg scales realised in MuJoCo and a tracker in its own frame."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from bench.sim.real import HiddenErrors, HiddenFrames, RealPlatform
from bench.sim.session import Session, Settled
from bench.sim.workspace import Workspace
from calib.errors import InputError
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from mjcf.builder import ENCODER_SLICE, build_model, leg_name
from mjcf.physical import true_displacements, true_poses

SCALES = HiddenErrors(joint_sigma=1e-3, offset_sigma=1e-3, scale_sigma=0.02)


@pytest.fixture(scope="module")
def real() -> RealPlatform:
    nominal = default_design()
    frames = HiddenFrames().draw(nominal, np.random.default_rng(4))
    return RealPlatform.from_seed(nominal, 7, SCALES, frames)


@pytest.fixture(scope="module")
def settled(real: RealPlatform) -> tuple[Session, Settled]:
    session = Session(real)
    p, q = Workspace().sample(real.nominal, 40, np.random.default_rng(3))
    return session, session.settle_poses(p, q)


def test_scales_are_drawn_after_the_joints_so_seeds_keep_their_joints() -> None:
    nominal = default_design()
    plain = RealPlatform.from_seed(nominal, 7, HiddenErrors(1e-3, 1e-3)).true
    scaled = RealPlatform.from_seed(nominal, 7, SCALES).true
    assert np.array_equal(plain.to_theta(42), scaled.to_theta(42))
    assert np.all(plain.leg_scales == 1.0)
    assert 1e-3 < np.max(np.abs(scaled.leg_scales - 1.0)) < 0.1


def test_encoders_read_commanded_displacement_while_the_slides_travel_s_q(
    real: RealPlatform, settled: tuple[Session, Settled]
) -> None:
    session, s = settled
    model, data = session.model, session.datas[0]
    slides = [int(model.joint(leg_name(i, "slide")).qposadr[0]) for i in range(6)]
    for j in (0, 17, 39):
        mujoco.mj_setState(model, data, s.states[j], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(model, data)
        x = data.qpos[slides]
        # The encoder is the actuator length gear * x = x / s: what was commanded.
        assert np.allclose(data.sensordata[ENCODER_SLICE], x / real.true.leg_scales, atol=1e-15)
        assert np.max(np.abs(s.encoders[j] - s.commands[j])) <= 1e-12
    R = quat_to_matrix(s.quaternions)
    assert np.max(np.abs(true_displacements(real.true, s.positions, R) - s.encoders)) <= 1e-12


def test_settled_pose_is_the_true_fk_with_scaled_legs(
    real: RealPlatform, settled: tuple[Session, Settled]
) -> None:
    _, s = settled
    fk = true_poses(real.true, s.commands).raise_on_failure()
    # The bar is 1e-9 m; measured 1.4e-13 m (the settle tolerance through J_x^-1).
    assert np.max(np.abs(fk.positions - s.positions)) <= 1e-12
    R = quat_to_matrix(s.quaternions)
    assert np.max(np.abs(fk.rotations - R)) <= 1e-12


def test_servo_dynamics_on_the_slide_do_not_depend_on_the_scale() -> None:
    """Same joints, scales 1 vs 1.05: same kp, kv on the slide (gear^2 * actuator gain)."""
    nominal = default_design()
    true = RealPlatform.from_seed(nominal, 7, HiddenErrors(1e-3)).true
    one = build_model(true)
    scaled = build_model(true.with_theta(np.concatenate([true.to_theta(42), np.full(6, 1.05)])))
    # Home moves with the scale (mid-stroke commands travel s q), so the tuned gains move a
    # little with the reflected mass there; compare the slide stiffness per tuned kp.
    for m in (one, scaled):
        gear = m.actuator_gear[:, 0]
        kp_slide = gear**2 * m.actuator_gainprm[:, 0]
        kv_slide = gear**2 * -m.actuator_biasprm[:, 2]
        assert np.allclose(kp_slide, kp_slide[0], rtol=1e-12)
        assert np.allclose(kv_slide / kp_slide, kv_slide[0] / kp_slide[0], rtol=1e-12)


def test_mujoco_reports_the_target_in_the_tracker_frame(
    real: RealPlatform, settled: tuple[Session, Settled]
) -> None:
    _, s = settled
    assert real.frames is not None
    p_tm, R_tm = platform_in_tracker(real.frames, s.positions, quat_to_matrix(s.quaternions))
    assert np.max(np.abs(s.measured_positions - p_tm)) <= 1e-12
    q = matrix_to_quat(R_tm)
    sign = np.sign(np.sum(q * s.measured_quaternions, axis=1))
    assert np.max(np.abs(s.measured_quaternions - sign[:, None] * q)) <= 1e-12
    # The tracker stands metres away: the reading is nothing like the platform pose.
    assert np.min(np.linalg.norm(s.measured_positions - s.positions, axis=1)) > 0.5


def test_the_base_frame_session_reads_the_platform_pose(real: RealPlatform) -> None:
    base = RealPlatform(real.nominal, real.true)
    session = Session(base)
    s = session.settle_poses(*Workspace().sample(real.nominal, 5, np.random.default_rng(1)))
    assert np.array_equal(s.measured_positions, s.positions)
    assert np.array_equal(s.measured_quaternions, s.quaternions)
    assert session.metadata()["frame"] == "base"


def test_measurements_say_the_frame_and_nothing_of_the_truth(
    real: RealPlatform, settled: tuple[Session, Settled]
) -> None:
    from bench.sim.sensors import EncoderModel, TrackerModel

    session, s = settled
    m = session.measure_settled(s, TrackerModel(location=(0.0, 0.0, 0.0)), EncoderModel(), 1)
    assert m.metadata["frame"] == "tracker"
    text = repr(m.metadata)
    assert real.frames is not None
    for transform in (real.frames.base_in_tracker, real.frames.marker_in_platform):
        for v in (*transform.position, *transform.quaternion):
            assert f"{v!r}"[:8] not in text


def test_frames_are_drawn_anywhere_in_the_room() -> None:
    nominal = default_design()
    placement = HiddenFrames()
    frames = [placement.draw(nominal, np.random.default_rng(k)) for k in range(200)]
    stands = [f.base_in_tracker.inverse() for f in frames]
    r = np.array([np.linalg.norm(t.position[:2]) for t in stands])
    z = np.array([t.position[2] for t in stands])
    up = np.array([t.rotation[2, 2] for t in stands])  # tracker z axis, base z component
    assert np.all((r >= 1.5) & (r <= 4.0)) and np.all((z >= -0.5) & (z <= 2.5))
    assert up.min() < -0.9 and up.max() > 0.9  # upside down and upright both occur
    radius = np.max(np.linalg.norm(nominal.platform_joints[:, :2], axis=1))
    marks = np.array([f.marker_in_platform.position for f in frames])
    assert np.max(np.linalg.norm(marks[:, :2], axis=1)) <= radius
    assert np.all((marks[:, 2] >= 0.0) & (marks[:, 2] <= 0.1))
    assert isinstance(frames[0], Frames)


def test_bad_hidden_error_and_placement_are_one_line_errors() -> None:
    with pytest.raises(InputError, match=r"HiddenErrors.scale_sigma: at most 0.1"):
        HiddenErrors(scale_sigma=0.5)
    with pytest.raises(InputError, match=r"HiddenErrors.scale_sigma: must be a finite"):
        HiddenErrors(scale_sigma=-0.01)
    with pytest.raises(InputError, match=r"HiddenFrames.distance"):
        HiddenFrames(distance=(4.0, 1.5))
