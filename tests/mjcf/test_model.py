"""The MJCF model: compiles cleanly, home closes every loop, export round-trips."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.errors import DesignError
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import default_design, hexapod_design
from mjcf import ModelOptions, build_model, export
from mjcf.__main__ import main
from mjcf.builder import (
    ENCODER_SLICE,
    GAP_SLICE,
    PLATFORM_POS,
    PLATFORM_POS_SLICE,
    PLATFORM_QUAT,
    PLATFORM_QUAT_SLICE,
    TRACKER_POS,
    TRACKER_POS_SLICE,
    TRACKER_QUAT,
    TRACKER_QUAT_SLICE,
    encoder_name,
    gap_sensor_name,
)
from tests.mujoco_checks import home_data, no_warnings


@pytest.mark.parametrize("gravity", [False, True])
def test_compiles_without_warnings_and_home_closes_loops(gravity: bool) -> None:
    model = build_model(default_design(), ModelOptions(gravity=gravity))
    data = home_data(model)
    no_warnings(data)
    gaps = data.sensordata[GAP_SLICE]
    assert np.max(np.abs(gaps)) <= 1e-12
    assert model.neq == 6 and model.nu == 6
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)


def test_encoders_read_drive_displacement_athome_data() -> None:
    design = hexapod_design(stroke_length=0.3)
    model = build_model(design)
    data = home_data(model)
    assert np.allclose(data.sensordata[ENCODER_SLICE], 0.15, rtol=0, atol=1e-15)
    assert np.allclose(data.sensordata[TRACKER_POS_SLICE], [0.0, 0.0, 0.6], rtol=0, atol=1e-12)


def test_sensor_layout_constants_match_the_model() -> None:
    model = build_model(default_design())
    names = [encoder_name(i) for i in range(6)] + [TRACKER_POS, TRACKER_QUAT]
    names += [gap_sensor_name(i) for i in range(6)] + [PLATFORM_POS, PLATFORM_QUAT]
    addresses = [int(model.sensor(name).adr[0]) for name in names]
    starts = [ENCODER_SLICE.start + i for i in range(6)]
    starts += [TRACKER_POS_SLICE.start, TRACKER_QUAT_SLICE.start]
    starts += [GAP_SLICE.start + 3 * i for i in range(6)]
    starts += [PLATFORM_POS_SLICE.start, PLATFORM_QUAT_SLICE.start]
    assert addresses == starts and model.nsensordata == PLATFORM_QUAT_SLICE.stop


def test_zero_length_leg_is_rejected_before_mujoco() -> None:
    d = default_design()
    # A home pose that puts leg 1's platform joint on its base joint.
    p_home = d.base_joints[0] - d.platform_joints[0]
    with pytest.raises(DesignError, match=r"leg 1: length .* m at home; b_i and a_i coincide"):
        build_model(d, home=(p_home, np.eye(3)))


def test_exported_scene_loads_and_holds_home_closed(tmp_path: Path) -> None:
    """The files stand on their own: load scene.xml, step 300 steps at home, loops stay shut."""
    paths = export(tmp_path, default_design())
    assert [p.name for p in paths] == ["hexapod.xml", "scene.xml"]
    text = paths[0].read_text()
    assert "<!--" in text and "solref" in text and 'class="leg_drive"' in text
    model = mujoco.MjModel.from_xml_path(str(paths[1]))
    assert model.ngeom == build_model(default_design()).ngeom + 1  # the floor
    data = home_data(model)
    for _ in range(300):
        mujoco.mj_step(model, data)
    no_warnings(data)
    # Gravity off, commands = home: the exported geometry (within 1e-15 of the built one,
    # mjcf.style) keeps the loops at round-off (1e-12 m is ~1e4 ulp at 0.6 m) and the
    # platform where the keyframe put it.
    assert np.max(np.abs(data.sensordata[GAP_SLICE])) <= 1e-12
    assert np.max(np.abs(data.qpos - model.key("home").qpos)) <= 1e-12


def test_cli_export(tmp_path: Path) -> None:
    assert main(["export", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scene.xml").exists()


def _bad_designs(tmp_path: Path) -> dict[str, Path]:
    """Design files the exporter must refuse, with a piece of the expected message."""
    d = default_design()
    write_design(d, tmp_path / "ok.json")
    cases: dict[str, str] = {
        "missing file": "",
        "joints": (tmp_path / "ok.json").read_text().replace('"base_joints"', '"base"', 1),
    }
    coincident = design_to_dict(d)
    coincident["base_joints"][1] = coincident["base_joints"][0]
    cases["coincident"] = json.dumps(coincident)
    files = {}
    for i, (label, text) in enumerate(cases.items()):
        path = tmp_path / f"bad{i}.json"
        if text:
            path.write_text(text)
        files[label] = path
    return files


def test_cli_export_bad_design_is_one_line_exit_2_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for label, design_file in _bad_designs(tmp_path).items():
        out = tmp_path / f"out_{label.replace(' ', '_')}"
        assert main(["export", "--out", str(out), "--design", str(design_file)]) == 2, label
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, (label, err)
        assert design_file.name in err, (label, err)
        assert not out.exists(), label


def test_exported_leg_scales_keep_their_precision(tmp_path: Path) -> None:
    """gear = 1/s sets what the encoder reads: the file carries it to round-off (1e-15)."""
    d = default_design()
    scales = np.array([1.02, 0.97, 1.0, 1.0, 1.001, 1.0])
    scaled = d.with_theta(np.concatenate([d.to_theta(42), scales]))
    model = mujoco.MjModel.from_xml_path(str(export(tmp_path, scaled)[0]))
    built = build_model(scaled)
    assert np.allclose(model.actuator_gear[:, 0], 1.0 / scales, rtol=1e-15, atol=0)
    assert np.allclose(model.actuator_gear, built.actuator_gear, rtol=1e-15, atol=0)
    assert np.allclose(model.key_qpos, built.key_qpos, rtol=0, atol=1e-15)
    data = home_data(model)
    assert np.allclose(data.sensordata[ENCODER_SLICE], model.key_ctrl[0], rtol=0, atol=1e-15)
    assert np.max(np.abs(data.sensordata[GAP_SLICE])) <= 1e-12
