"""The MJCF model: compiles cleanly, home closes every loop, export round-trips."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.errors import DesignError
from calib.geometry import default_design, hexapod_design
from mjcf import ModelOptions, build_model, export
from mjcf.__main__ import main


def _home(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize("gravity", [False, True])
def test_compiles_without_warnings_and_home_closes_loops(gravity: bool) -> None:
    model = build_model(default_design(), ModelOptions(gravity=gravity))
    data = _home(model)
    assert all(w.number == 0 for w in data.warning)
    gaps = data.sensordata[13:31]
    assert np.max(np.abs(gaps)) <= 1e-12
    assert model.neq == 6 and model.nu == 6
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)


def test_encoders_read_drive_displacement_at_home() -> None:
    design = hexapod_design(stroke_length=0.3)
    model = build_model(design)
    data = _home(model)
    assert np.allclose(data.sensordata[:6], 0.15, rtol=0, atol=1e-15)
    assert np.allclose(data.sensordata[6:9], [0.0, 0.0, 0.6], rtol=0, atol=1e-12)


def test_zero_length_leg_is_rejected_before_mujoco() -> None:
    d = default_design()
    # A home pose that puts leg 1's platform joint on its base joint.
    p_home = d.base_joints[0] - d.platform_joints[0]
    with pytest.raises(DesignError, match=r"leg 1: length .* m at home; b_i and a_i coincide"):
        build_model(d, home=(p_home, np.eye(3)))


def test_export_writes_model_and_scene_that_compile(tmp_path: Path) -> None:
    paths = export(tmp_path, default_design())
    assert [p.name for p in paths] == ["hexapod.xml", "scene.xml"]
    text = paths[0].read_text()
    assert "<!--" in text and "solref" in text
    model = mujoco.MjModel.from_xml_path(str(paths[1]))
    data = _home(model)
    assert all(w.number == 0 for w in data.warning)
    assert np.max(np.abs(data.sensordata[13:31])) <= 1e-12


def test_cli_export(tmp_path: Path) -> None:
    assert main(["export", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scene.xml").exists()
    assert main(["export", "--out", str(tmp_path), "--design", str(tmp_path / "none.json")]) == 2
