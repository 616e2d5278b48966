"""The bench's point tracker: reflector sites and sensors in MuJoCo, hidden targets, noise.

MuJoCo's own position sensors (framepos of each reflector site, referred to the tracker
site) must report what the truth's kinematics predict, y = T_tb (p + R c_k), with the
platform where the true forward kinematics of the command puts it.
"""

from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from bench.sim.points import PointTrackerModel, measure_points
from bench.sim.real import HiddenErrors, HiddenFrames, HiddenTargets, PointTargets, RealPlatform
from bench.sim.sensors import EncoderModel
from bench.sim.session import Session
from bench.sim.workspace import Workspace
from calib.errors import InputError
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform
from calib.observations.points import PointNoise, read_point_csv, write_point_csv
from mjcf.builder import POINT_SENSOR, TRACKER_FRAME_SITE, build_model
from mjcf.physical import true_poses

ERRORS = HiddenErrors(joint_sigma=1e-3, offset_sigma=1e-3, scale_sigma=0.02)


def _platform(frame: str, m: int) -> RealPlatform:
    nominal = default_design()
    frames = None
    if frame == "tracker":
        drawn = HiddenFrames().draw(nominal, np.random.default_rng(21))
        frames = Frames(drawn.base_in_tracker, Transform.identity())
    targets = HiddenTargets(m).draw(nominal, np.random.default_rng(22))
    return RealPlatform.from_seed(nominal, 23, ERRORS, frames, targets)


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_mujoco_point_sensors_report_the_truths_points(frame: str) -> None:
    real = _platform(frame, 3)
    assert real.targets is not None
    session = Session(real)  # gravity off: the settled pose is the true FK of the command
    p, q = Workspace().sample(real.nominal, 12, np.random.default_rng(24))
    s = session.settle_poses(p, q)
    fk = true_poses(real.true, s.commands).raise_on_failure()
    world = np.einsum("nab,kb->nka", fk.rotations, real.targets.true) + fk.positions[:, None]
    expected = world if real.frames is None else real.frames.base_in_tracker.apply(world)
    assert s.measured_points.shape == (12, 3, 3)
    # Settle tolerance 1e-13 m and the FK's own tolerance, over lever arms below 1 m.
    assert np.max(np.abs(s.measured_points - expected)) <= 1e-12
    # The reflectors' sensors are referred to the tracker site (MuJoCo reports T_tb y).
    sensor = session.model.sensor(POINT_SENSOR.format(k=2))
    if frame == "tracker":
        assert sensor.reftype == mujoco.mjtObj.mjOBJ_SITE
        assert session.model.site(int(sensor.refid[0])).name == TRACKER_FRAME_SITE
    else:
        assert int(sensor.refid[0]) == -1


def test_a_platform_without_reflectors_has_no_point_sensors() -> None:
    nominal = default_design()
    plain = build_model(nominal)
    with_points = build_model(nominal, targets=np.zeros((2, 3)))
    assert with_points.nsensor == plain.nsensor + 2
    assert with_points.nsensordata == plain.nsensordata + 6
    real = RealPlatform.from_seed(nominal, 1)
    s = Session(real).settle_poses(*Workspace().sample(nominal, 2, np.random.default_rng(0)))
    assert s.measured_points.shape == (2, 0, 3)


def test_hidden_targets_lie_on_the_platform_and_their_nominal_is_a_few_mm_off() -> None:
    nominal = default_design()
    radius = float(np.max(np.linalg.norm(nominal.platform_joints[:, :2], axis=1)))
    t = HiddenTargets(200, nominal_sigma=3e-3).draw(nominal, np.random.default_rng(5))
    assert t.count == 200
    assert np.all(np.linalg.norm(t.true[:, :2], axis=1) <= radius)
    assert np.all((t.true[:, 2] >= 0) & (t.true[:, 2] <= 0.5 * radius))
    # 600 normal draws: their RMS within 4 sd (sqrt(1 / (2 * 600)) relative) of 3 mm.
    rms = float(np.sqrt(np.mean((t.nominal - t.true) ** 2)))
    assert abs(rms / 3e-3 - 1) < 4 * np.sqrt(1 / 1200)
    again = HiddenTargets(200, nominal_sigma=3e-3).draw(nominal, np.random.default_rng(5))
    assert np.array_equal(again.true, t.true)
    with pytest.raises(InputError, match=r"HiddenTargets.count: must be a positive integer"):
        HiddenTargets(0)
    with pytest.raises(InputError, match=r"PointTargets: 2 true but 1 nominal"):
        PointTargets(np.zeros((2, 3)), np.zeros((1, 3)))


def test_point_noise_grows_with_range_from_the_frames_origin() -> None:
    rng = np.random.default_rng(8)
    y = rng.uniform(-3.0, 3.0, (2000, 2, 3))
    tracker = PointTrackerModel(sigma_point=5e-6, distance_coefficient=4e-6)
    e = tracker.sample(y, np.random.default_rng(9)) - y
    sigma = 5e-6 + 4e-6 * np.linalg.norm(y, axis=-1)
    ms = float(np.mean((e / sigma[..., None]) ** 2))
    # 12000 unit normals squared: mean 1, sd sqrt(2 / 12000); 4 sd.
    assert abs(ms - 1) < 4 * np.sqrt(2 / e.size)
    assert PointTrackerModel(0.0).is_ideal and PointTrackerModel(0.0).noise(EncoderModel()) is None
    with pytest.raises(InputError, match=r"PointTrackerModel.sigma_point: must be a finite"):
        PointTrackerModel(-1.0)


def test_point_files_carry_the_noise_and_the_frame_never_the_truth(tmp_path: Path) -> None:
    real = _platform("tracker", 2)
    assert real.targets is not None and real.frames is not None
    session = Session(real)
    s = session.settle_poses(*Workspace().sample(real.nominal, 6, np.random.default_rng(2)))
    tracker, encoder = PointTrackerModel(1e-5, 2e-6), EncoderModel(resolution=1e-6)
    m = measure_points(s, tracker, encoder, 3, session.metadata())
    assert m.points.shape == (6, 2, 3)
    assert m.metadata["frame"] == "tracker"
    expected = PointNoise(1e-5, 2e-6, np.sqrt(1e-12 / 12)).to_metadata()
    assert m.metadata["point_noise"] == expected["point_noise"]
    # A noise-free file carries no point_noise (PointNoise needs a positive point sigma).
    assert "point_noise" not in measure_points(s, PointTrackerModel(0.0), encoder, 3, {}).metadata
    path = tmp_path / "p.csv"
    write_point_csv(m, path)
    back = read_point_csv(path)
    assert np.array_equal(back.points, m.points) and back.metadata == m.metadata
    for file in (path, tmp_path / "p.meta.json"):
        numbers = np.abs([float(x) for x in re.findall(NUMBER, file.read_text())])
        hit = np.isclose(numbers[:, None], secrets(real)[None], rtol=1e-12, atol=0.0)
        assert not hit.any(), (file, numbers[hit.any(axis=1)])


NUMBER = r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?"


def secrets(real: RealPlatform) -> NDArray[np.float64]:
    """|coordinates| of the hidden reflectors and tracker placement (none may leak)."""
    assert real.targets is not None and real.frames is not None
    tb = real.frames.base_in_tracker
    out: NDArray[np.float64] = np.abs(
        np.concatenate([real.targets.true.ravel(), tb.position, tb.quaternion])
    )
    return out
