"""The virtual bench: fidelity, determinism, stroke limits, measurement files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.common.errors import SimulationError
from bench.sim.fidelity import gravity_floor, ik_residuals
from bench.sim.real import HiddenErrors, RealPlatform
from bench.sim.sensors import EncoderModel, TrackerModel, pose_noise
from bench.sim.session import Session, SettleCriterion, expected_settle_steps
from bench.sim.settled import ramp_controls, ramp_steps
from bench.sim.workspace import Workspace
from calib.errors import InputError, WorkspaceError
from calib.mechanism.design import default_design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.ik import inverse_jacobian
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.noise import PoseNoise, noise_from_metadata
from calib.observations.poses import read_csv, write_csv
from mjcf import ModelOptions


@pytest.fixture(scope="module")
def real() -> RealPlatform:
    return RealPlatform.from_seed(default_design(), 7)


@pytest.fixture(scope="module")
def poses() -> tuple[np.ndarray, np.ndarray]:
    return Workspace().sample(default_design(), 300, np.random.default_rng(3))


def test_hidden_errors_are_seeded(real: RealPlatform) -> None:
    again = RealPlatform.from_seed(default_design(), 7)
    assert again.true.allclose(real.true)
    deviation = np.abs(real.true.to_theta() - real.nominal.to_theta())
    assert 1e-5 < deviation.max() < 5e-3
    assert real.seed == 7


def test_gravity_off_settled_poses_satisfy_hidden_geometry(
    real: RealPlatform, poses: tuple[np.ndarray, np.ndarray]
) -> None:
    settled = Session(real).settle_poses(*poses)
    assert np.max(np.abs(ik_residuals(real.true, settled))) <= 1e-12
    # The nominal command is not what the true machine reaches: the errors are visible.
    assert np.max(np.abs(settled.positions - poses[0])) > 1e-5
    assert np.all(settled.steps < 200)


def test_gravity_on_floor_is_bounded_by_compliance(real: RealPlatform) -> None:
    report = gravity_floor(real, n=30, seed=1)
    print(f"gravity-on floor {report.measured:.3e} m (compliance bound {report.predicted:.3e} m)")
    # The bound is the static gap f R / (K I); the settled state still moves by < 1e-13 m
    # per step (the criterion's velocity bound), hence the 1e-13 m allowance. The floor
    # is the sag of a 1 kg platform on six stiff loops: nm-level, far above round-off.
    assert 1e-10 < report.measured <= report.predicted + 1e-13


def test_sequential_path_agrees_with_from_home(
    real: RealPlatform, poses: tuple[np.ndarray, np.ndarray]
) -> None:
    """Each pose from the previous one, as a machine moves along a path: same settled poses."""
    p, q = poses[0][:40], poses[1][:40]
    session = Session(real)
    home = session.settle_poses(p, q)
    path = session.settle_poses(p, q, start="sequential")
    assert np.max(np.abs(ik_residuals(real.true, path))) <= 1e-12
    assert np.all(np.diff(path.sim_time) > 0)  # one clock along the path
    # Both are the true FK of the same leg lengths to within the settle tolerance on each
    # leg (1e-13 m), so they differ by at most |J_x^-1| (|dq_home| + |dq_path|) per pose.
    R = quat_to_matrix(home.quaternions)
    J_inv_norm = np.linalg.norm(
        np.linalg.inv(inverse_jacobian(real.true, home.positions, R)), ord=2, axis=(1, 2)
    )
    bound = J_inv_norm * 2 * np.sqrt(6) * 1e-12
    assert np.all(np.linalg.norm(path.positions - home.positions, axis=1) <= bound)
    fk = forward_kinematics(real.true, path.encoders)
    assert np.max(np.abs(fk.positions - path.positions)) <= np.max(bound)


def test_bit_identical_whatever_the_threads(
    real: RealPlatform, poses: tuple[np.ndarray, np.ndarray]
) -> None:
    p, q = poses[0][:60], poses[1][:60]
    tracker, encoder = TrackerModel(), EncoderModel(resolution=1e-7, noise_sigma=1e-7)
    one = Session(real, threads=1).measure(p, q, tracker, encoder, seed=11)
    two = Session(real, threads=2).measure(p, q, tracker, encoder, seed=11)
    for a, b in ((one.positions, two.positions), (one.quaternions, two.quaternions)):
        assert np.array_equal(a, b)
    assert np.array_equal(one.encoders, two.encoders)


def test_a_mujoco_warning_raises() -> None:
    """Commands MuJoCo flags, on a machine without stroke (so nothing stops them earlier)."""
    free = RealPlatform.perfect(default_design().with_stroke(None))
    step = Session(free, criterion=SettleCriterion(command_step=1e12))  # commands as steps
    commands = np.full((3, 6), 0.1)
    commands[1, 2] = 1e11  # |ctrl| > mjMAXVAL: mjWARN_BADCTRL, and rollout stops the pose
    with pytest.raises(SimulationError, match=r"pose 1: MuJoCo warning .* reset the simulation"):
        step.settle(commands)
    commands[1, 2] = 50.0  # finite but 50 m: the servo force blows the step up
    with pytest.raises(SimulationError, match=r"pose 1: MuJoCo warning"):
        step.settle(commands)
    # Ramped, 50 m is refused before any step; 1 m pulls the machine apart beyond reach.
    ramped = Session(free)
    with pytest.raises(WorkspaceError, match=r"pose 1: a move of 50 m takes 5000 steps"):
        ramped.settle(commands)
    commands[1, 2] = 1.0
    with pytest.raises(SimulationError, match=r"pose 1: MuJoCo warning"):
        ramped.settle(commands)


def test_noise_tied_criterion_keeps_the_noise_free_bar() -> None:
    ideal = SettleCriterion.for_noise(TrackerModel.ideal(), EncoderModel())
    assert ideal == SettleCriterion()
    noisy = SettleCriterion.for_noise(TrackerModel(), EncoderModel())
    assert noisy.position_tol == 1e-8 and noisy.first_chunk == expected_settle_steps(1e-8)
    assert noisy.first_chunk < ideal.first_chunk


def test_command_outside_stroke_names_leg_and_limit(real: RealPlatform) -> None:
    session = Session(real)
    commands = np.full((4, 6), 0.1)
    commands[3, 4] = 0.213
    with pytest.raises(
        WorkspaceError, match=r"pose 3, leg 5: command 0\.213 m above stroke max 0\.2 m"
    ):
        session.settle(commands)
    commands[3, 4] = -0.01
    with pytest.raises(WorkspaceError, match=r"leg 5.*below stroke min 0 m"):
        session.settle(commands)


def test_measurements_round_trip(real: RealPlatform, tmp_path: Path) -> None:
    session = Session(real)
    p, q = Workspace().sample(real.nominal, 20, np.random.default_rng(5))
    m = session.measure(p, q, TrackerModel(outlier_rate=0.1), EncoderModel(1e-6), seed=2)
    path = tmp_path / "m.csv"
    write_csv(m, path)
    back = read_csv(path)
    assert np.array_equal(back.positions, m.positions)
    assert np.array_equal(back.quaternions, m.quaternions)
    assert np.array_equal(back.encoders, m.encoders)
    assert back.metadata["noise_seed"] == 2
    # A measurement file mirrors a real machine's data: nothing about the hidden truth.
    assert not any("hidden" in key or "true" in key for key in back.metadata)
    assert 7 not in back.metadata.values()


def test_the_sidecar_states_the_noise_in_calibs_vocabulary(
    real: RealPlatform, tmp_path: Path
) -> None:
    # calib reads only "noise"; the sensor settings stay beside it as provenance.
    session = Session(real)
    p, q = Workspace().sample(real.nominal, 3, np.random.default_rng(4))
    tracker = TrackerModel(position_sigma=1e-5, orientation_sigma=5e-5)
    encoder = EncoderModel(resolution=4e-7 * np.sqrt(12), noise_sigma=3e-7)
    write_csv(session.measure(p, q, tracker, encoder, seed=2), tmp_path / "m.csv")
    back = read_csv(tmp_path / "m.csv")
    assert noise_from_metadata(back.metadata) == PoseNoise(1e-5, 5e-5, 5e-7)
    assert back.metadata["tracker"]["position_sigma"] == 1e-5
    # Noise growing with distance is beyond calib's model: no "noise" rather than a wrong one.
    assert pose_noise(TrackerModel(distance_coefficient=1e-6), encoder) is None


def test_noise_is_drawn_on_top_of_one_settle(real: RealPlatform) -> None:
    session = Session(real)
    p, q = Workspace().sample(real.nominal, 10, np.random.default_rng(5))
    settled = session.settle_poses(p, q)
    ideal = session.measure_settled(settled, TrackerModel.ideal(), EncoderModel(), seed=0)
    assert np.array_equal(ideal.positions, settled.positions)
    noisy = [
        session.measure_settled(settled, TrackerModel(), EncoderModel(), seed=s) for s in (1, 2)
    ]
    spread = noisy[0].positions - settled.positions
    assert 1e-7 < np.std(spread) < 1e-4
    assert not np.array_equal(noisy[0].positions, noisy[1].positions)


def test_configs_validate_fields() -> None:
    with pytest.raises(InputError, match="joint_sigma"):
        HiddenErrors(joint_sigma=-1.0)
    with pytest.raises(InputError, match="position_sigma"):
        TrackerModel(position_sigma=float("nan"))
    with pytest.raises(InputError, match="outlier_rate"):
        TrackerModel(outlier_rate=2.0)
    with pytest.raises(InputError, match="resolution"):
        EncoderModel(resolution=-1e-6)
    with pytest.raises(InputError, match="timestep"):
        ModelOptions(timestep=0.0)
    with pytest.raises(InputError, match="margin"):
        Workspace(margin=-1.0)


def test_far_commands_that_blew_up_or_flipped_as_steps_settle_when_ramped() -> None:
    """Two commands at the edge of the run's workspace on the machine of `bench run --seed 5`
    (hidden seed 16823399, the run's 3 mm joint errors). Given as steps (the bench before
    commands were ramped), the first blows up (MuJoCo resets it) and the second comes to
    rest in another assembly mode, 0.17 m from the FK of its legs; both are named by their
    number from `first`. Ramped (the default), both settle at that FK, and every pose of
    the batch exactly as alone."""
    real = RealPlatform.from_seed(default_design(), 16823399, HiddenErrors(3e-3))
    blow = [0.18077995, 0.03944135, 0.14855258, 0.04792524, 0.05812395, 0.14281168]
    flip = [0.17536197845072235, 0.04367721667213491, 0.14420045810549387,
            0.0449983652905931, 0.06191453203428539, 0.1382556196872617]  # fmt: skip
    ok = [0.11] * 6
    step = Session(real, criterion=SettleCriterion(command_step=1.0))
    with pytest.raises(SimulationError, match=r"pose 11: MuJoCo warning .* reset"):
        step.settle(np.array([ok, blow]), first=10)
    with pytest.raises(SimulationError, match=r"pose 11: .* another assembly mode, 0\.17"):
        step.settle(np.array([ok, flip]), first=10)
    session = Session(real)
    settled = session.settle(np.array([ok, blow, flip, ok]))
    fk = forward_kinematics(real.true, settled.commands).raise_on_failure()
    assert np.max(np.abs(settled.positions - fk.positions)) <= 1e-12
    for j, c in enumerate((ok, blow, flip, ok)):
        alone = session.settle(np.array([c]))
        assert np.array_equal(alone.states[0], settled.states[j])


def test_ramp_moves_each_leg_at_most_the_command_step_and_ends_at_the_target() -> None:
    start = np.full((2, 6), 0.1)
    target = start + np.array([[0.095, -0.03, 0, 0, 0, 0], [0.004, 0, 0, 0, 0, 0.001]])
    ramp = ramp_steps(start, target, 0.01)
    assert ramp.tolist() == [10, 1]
    whole = ramp_controls(start, target, ramp, np.zeros(2, dtype=np.int64), 14)
    steps = np.diff(np.concatenate([start[:, None], whole], axis=1), axis=1)
    assert np.max(np.abs(steps)) <= 0.01
    assert np.array_equal(whole[0, 9:], np.broadcast_to(target[0], (5, 6)))
    assert np.array_equal(whole[1], np.broadcast_to(target[1], (14, 6)))
    # A later round continues the same ramp (the controls depend on the step number only).
    later = ramp_controls(start, target, ramp, np.full(2, 5, dtype=np.int64), 9)
    assert np.array_equal(later, whole[:, 5:])
