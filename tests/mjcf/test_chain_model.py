"""MJCF models of PUS and RSS machines: compile, close at home, drive, export round trip."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.files.chain_json import chain_design_to_dict, write_chain_design
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.rotations import quat_to_matrix
from mjcf.__main__ import main
from mjcf.chain_builder import build_chain_model
from mjcf.names import ENCODER_SLICE, GAP_SLICE, PLATFORM_POS_SLICE, PLATFORM_QUAT_SLICE
from mjcf.options import ModelOptions
from tests.chain_sets import nominal_sets, perturbed, size
from tests.mujoco_checks import home_data, no_warnings

SETS = nominal_sets()
KINDS = ["pus", "rss", "pus-micro", "rss-micro", "pus-large", "rss-large"]


def _chains(name: str) -> PusChains | RssChains:
    chains = perturbed(SETS[name], 17)
    assert isinstance(chains, PusChains | RssChains)
    return chains


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("name", KINDS)
def test_compiles_and_home_closes_every_loop(name: str, gravity: bool) -> None:
    chains = _chains(name)
    model = build_chain_model(chains, ModelOptions(gravity=gravity))
    data = home_data(model)
    no_warnings(data)
    assert model.neq == 6 and model.nu == 6
    # Round-off of the kinematic chain, which grows with the lengths (1e-15 m at 0.3 m).
    assert np.max(np.abs(data.sensordata[GAP_SLICE])) <= 1e-15 * max(1.0, size(chains) / 0.3)


@pytest.mark.parametrize("name", KINDS)
def test_servos_drive_the_actuators_and_the_pose_is_the_forward_kinematics(name: str) -> None:
    """Stepped by hand (no session): a command inside the stroke is reached and held with
    no MuJoCo warning, and the platform stands where the chains' FK puts it."""
    chains = _chains(name)
    model = build_chain_model(chains)
    data = home_data(model)
    lo, hi = chains.stroke or (-0.1, 0.1)
    target = data.ctrl + 0.05 * (hi - lo) * np.array([1, -1, 0.5, -0.5, 0.3, 0])
    for k in range(1, 401):
        # The ramp of bench.sim.settled: a tenth of the move per step over 10 steps.
        data.ctrl[:] = data.ctrl + (target - data.ctrl) / max(1, 11 - k) if k <= 10 else target
        mujoco.mj_step(model, data)
    no_warnings(data)
    q = data.sensordata[ENCODER_SLICE]
    np.testing.assert_allclose(q, target, rtol=0, atol=1e-12)
    assert np.max(np.abs(data.sensordata[GAP_SLICE])) <= 1e-13
    p = data.sensordata[PLATFORM_POS_SLICE]
    R = quat_to_matrix(data.sensordata[PLATFORM_QUAT_SLICE])
    fk = forward_kinematics(chains, q[None], p, R).raise_on_failure()
    assert np.max(np.abs(fk.positions[0] - p)) <= 1e-12


@pytest.mark.parametrize("name", ["pus", "rss"])
def test_export_writes_the_bench_model(name: str, tmp_path: Path) -> None:
    chains = _chains(name)
    write_chain_design(chains.design, tmp_path / "design.json")
    assert main(["export", "--design", str(tmp_path / "design.json"), "--out", str(tmp_path)]) == 0
    exported = mujoco.MjModel.from_xml_path(str(tmp_path / "hexapod.xml"))
    built = build_chain_model(chains)
    fields = ("body_pos", "body_quat", "body_inertia", "jnt_axis", "site_pos", "key_qpos",
              "dof_armature", "dof_damping", "actuator_gainprm", "actuator_biasprm")  # fmt: skip
    for field in fields:
        a, b = getattr(exported, field), getattr(built, field)
        assert np.max(np.abs(a - b)) <= 1e-15 * max(1.0, np.max(np.abs(b))), field
    mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))


def test_export_names_a_bad_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = chain_design_to_dict(SETS["rss"].design)
    data["motor_axes"][4] = [0.0, 0.0, 0.0]
    (tmp_path / "bad.json").write_text(json.dumps(data))
    assert main(["export", "--design", str(tmp_path / "bad.json"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert (
        err
        == f"error: {tmp_path / 'bad.json'}: motor_axes: leg 5 has length 0, not a unit vector\n"
    )
    assert not (tmp_path / "hexapod.xml").exists()
