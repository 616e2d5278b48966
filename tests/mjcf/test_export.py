"""The exported files: the bench's model to round-off, written as Menagerie writes MJCF,
a scene scaled to the design, and the output rule (one-line errors, both files or none)."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pytest

from calib.errors import InputError
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import Design, default_design
from calib.mechanism.frames import Frames, Transform
from mjcf import ModelOptions, build_model, export, model_xml
from mjcf.__main__ import main
from mjcf.style import short_number
from tests.designs import DESIGNS


def _scaled() -> Design:
    d = default_design()
    return d.with_theta(np.concatenate([d.to_theta(42), [1.02, 0.97, 1.0, 1.0, 1.001, 1.0]]))


CASES = {**DESIGNS, "leg scales": _scaled()}


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        value = getattr(model, name) if not name.startswith("_") else None
        if isinstance(value, np.ndarray) and value.dtype.kind in "fiu":
            out[name] = value
    return out


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("case", list(CASES))
def test_the_exported_file_compiles_to_the_bench_model(case: str, gravity: bool) -> None:
    """Every numeric array of the compiled file equals the built model's within 1e-14 of
    max(|value|, 1): the rounding removes float noise, never physics."""
    options = ModelOptions(gravity=gravity)
    built = _arrays(build_model(CASES[case], options))
    loaded = _arrays(mujoco.MjModel.from_xml_string(model_xml(CASES[case], options)))
    assert built.keys() == loaded.keys()
    for name, value in built.items():
        other = loaded[name]
        assert other.shape == value.shape, name
        if value.dtype.kind in "iu":
            assert np.array_equal(other, value), name
        else:
            assert np.all(np.abs(other - value) <= 1e-14 * np.maximum(np.abs(value), 1.0)), name


@pytest.mark.parametrize(
    ("value", "tolerance", "text"),
    [
        (0.6000000000000001, 1e-15, "0.6"),
        (0.09999999999999987, 6e-16, "0.1"),
        (-2.5e-17, 6e-16, "0"),
        (30.0, 3e-14, "30"),
        (1e-05, 1e-20, "1e-5"),
        (66448848.37974813, 6.6e-8, "66448848.3797481"),
        (0.9803921568627451, 1e-15, "0.980392156862745"),
        (-0.0, 0.0, "0"),
        (2.5e20, 1.0, "2.5e20"),
    ],
)
def test_short_number_is_the_shortest_text_within_the_tolerance(
    value: float, tolerance: float, text: str
) -> None:
    assert short_number(value, tolerance) == text
    assert abs(float(text) - value) <= tolerance


def test_the_file_reads_as_menagerie_writes_it() -> None:
    xml = model_xml(default_design())
    root = ET.fromstring(xml)
    geometry = ("pos", "quat", "fromto", "size", "qpos", "ctrl", "ctrlrange", "gear")
    numbers = [
        token
        for elem in root.iter()
        for name, value in elem.attrib.items()
        if name in geometry
        for token in value.split()
    ]
    # No float noise: 0.6000000000000001, 0.09999999999999998 or 1e-17 next to a 0.6 m design.
    assert not [n for n in numbers if re.search(r"(0000000|9999999)\d$", n)], numbers
    assert not [n for n in numbers if "e-" in n], numbers
    for elem in root.iter():
        if elem.tag in ("body", "site", "geom"):
            assert elem.get("pos") != "0 0 0" and elem.get("quat") != "1 0 0 0", elem.attrib
    key, actuators = root.find("keyframe/key"), root.find("actuator")
    assert key is not None and actuators is not None
    assert key.get("qpos") == "0 0 0.1 " * 6 + "0 0 0.6 1 0 0 0"
    assert [a.tag for a in actuators] == ["position"] * 6
    assert root.find("worldbody/body[@name='platform']/freejoint") is not None
    drive = root.find("default/default/default[@class='leg_drive']/position")
    assert drive is not None and drive.get("kp") and drive.get("ctrlrange") == "0 0.2"
    # Loop closures keep their explicit solref / solimp.
    for connect in root.iter("connect"):
        assert connect.get("solref") == "0.002 0.5" and connect.get("solimp") == "0.9999 0.9999"
    # Comments say where the numbers come from, before each section (to_xml drops them).
    for section in ("option", "equality", "actuator", "sensor", "keyframe"):
        assert re.search(rf"-->\s*<{section}[ >]", xml), section
    assert "(mjcf.servo)" in xml and "J (2 pi / lead)^2" in xml and "refsafe" in xml


NAME = re.compile(
    r"(leg[1-6]_[a-z0-9_]+|platform(_[a-z]+)?|tracker(_[a-z]+)?|base_[a-z]+|point[1-9]_[a-z]+"
    r"|home|leg|leg_drive|platform|base|main|world)"
)


def test_every_element_follows_the_owner_part_naming_scheme() -> None:
    frames = Frames(Transform(np.array([2.0, 0.0, 0.5]), np.eye(3)), Transform.identity())
    model = build_model(default_design(), frames=frames, targets=np.zeros((2, 3)))
    names = [n for n in model.names.decode().split("\x00") if n]
    assert "hexapod" in names
    bad = [n for n in names if n != "hexapod" and not NAME.fullmatch(n)]
    assert not bad, bad
    for i in range(1, 7):
        for name in ("slide", "drive", "encoder", "gap", "loop", "top", "platform_joint"):
            assert f"leg{i}_{name}" in names
    assert {"point1_target", "point2_pos", "tracker", "tracker_pos"} <= set(names)


@pytest.mark.parametrize("size", list(DESIGNS))
def test_scene_is_centred_on_the_design_and_scaled_to_it(tmp_path: Path, size: str) -> None:
    design = DESIGNS[size]
    scene = export(tmp_path, design)[1]
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    platform = data.xpos[model.body("platform").id]
    floor = model.geom("floor")
    # Centre halfway between the floor and the platform, extent the box's diagonal.
    mid = 0.5 * (platform[2] + floor.pos[2])
    radius = float(np.max(np.linalg.norm(design.base_joints[:, :2], axis=1)))
    assert np.allclose(model.stat.center, [0.0, 0.0, mid], rtol=0, atol=2e-3 * radius)
    assert model.stat.extent == pytest.approx(
        np.hypot(2 * radius, platform[2] - floor.pos[2]), rel=2e-3
    )
    camera = data.cam_xpos[model.camera("overview").id]
    distance = np.linalg.norm(camera - model.stat.center)
    assert distance == pytest.approx(1.75 * model.stat.extent, rel=5e-3)
    assert model.light("top").pos[2] > platform[2] + model.stat.extent
    assert floor.size[0] == pytest.approx(10.0 * radius, rel=1e-3)
    assert floor.pos[2] < design.base_joints[:, 2].min()


def test_cli_export_writes_both_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new" / "folder"
    assert main(["export", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["hexapod.xml", "scene.xml"]
    assert capsys.readouterr().out.split() == [str(out / "hexapod.xml"), str(out / "scene.xml")]


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("error: ")
    assert captured.err.count("\n") == 1, captured.err
    return captured.err


def test_cli_refuses_an_empty_out_and_writes_nothing_here(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    for empty in ("", "  "):
        assert "--out: empty path" in _refused(capsys, ["export", "--out", empty])
    assert list(tmp_path.iterdir()) == []


def test_cli_refuses_an_out_that_is_a_file_or_under_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    existing = tmp_path / "model.xml"
    existing.write_text("mine")
    err = _refused(capsys, ["export", "--out", str(existing)])
    assert f"--out {existing}: is a file, not a folder" in err
    err = _refused(capsys, ["export", "--out", str(existing / "sub")])
    assert f"{existing} is a file, not a folder" in err
    assert existing.read_text() == "mine" and sorted(tmp_path.iterdir()) == [existing]


def test_cli_refuses_to_overwrite_its_design(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design = tmp_path / "hexapod.xml"
    write_design(default_design(), design)  # a geometry JSON under the model's name
    before = design.read_text()
    err = _refused(capsys, ["export", "--out", str(tmp_path), "--design", str(design)])
    assert "would overwrite the design" in err
    assert design.read_text() == before and not (tmp_path / "scene.xml").exists()


def test_cli_names_the_file_and_fields_of_a_design_whose_legs_cannot_reach_home(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = design_to_dict(default_design())
    data["leg_offsets"] = [0.1] * 6  # 0.2 m legs at mid-stroke, joints 0.6 m apart
    path = tmp_path / "short_legs.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    err = _refused(capsys, ["export", "--out", str(out), "--design", str(path)])
    assert err.startswith(f"error: {path}: fields leg_offsets, leg_scales and stroke: ")
    assert "0.2 to 0.2 m" in err and "cannot reach a home pose" in err
    assert not out.exists()


def test_a_failed_write_leaves_neither_file(tmp_path: Path) -> None:
    out = tmp_path / "a"
    out.mkdir()
    (out / "scene.xml").mkdir()  # the scene cannot replace a folder: refused before writing
    with pytest.raises(InputError, match=r"scene.xml is a folder"):
        export(out, default_design())
    assert sorted(os.listdir(out)) == ["scene.xml"] and (out / "scene.xml").is_dir()


def test_a_failed_write_removes_the_folders_it_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []
    real = sys.modules["mjcf.export"]._temporary

    @contextlib.contextmanager
    def full_disk(path: Path) -> Iterator[Path]:
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        with real(path) as tmp:
            yield tmp

    # mjcf.export the module (the package re-exports the function under that name).
    monkeypatch.setattr(sys.modules["mjcf.export"], "_temporary", full_disk)
    with pytest.raises(InputError, match=r"cannot write \(No space left on device\)"):
        export(tmp_path / "new" / "out", default_design())
    assert len(calls) == 2 and list(tmp_path.iterdir()) == []


def test_a_folder_in_place_of_the_model_is_refused_naming_out_and_nothing_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mm" / "hexapod.xml").mkdir(parents=True)
    err = _refused(capsys, ["export", "--out", "mm"])
    assert err == "error: --out mm: mm/hexapod.xml is a folder; remove it or give another folder\n"
    assert os.listdir(tmp_path / "mm") == ["hexapod.xml"]
    assert os.listdir(tmp_path / "mm" / "hexapod.xml") == []


def test_an_out_that_cannot_be_created_is_named_before_the_design_is_read(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design = tmp_path / "d.json"
    design.write_text("{}")  # not a design: reading it would be the error
    err = _refused(capsys, ["export", "--out", "/proc/m", "--design", str(design)])
    assert err.startswith("error: --out /proc/m: cannot create the folder in /proc")
    assert str(design) not in err


def test_a_rename_that_fails_after_the_first_puts_the_first_file_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    module = sys.modules["mjcf.export"]
    (tmp_path / "hexapod.xml").write_text("old model")
    renames: list[str] = []
    real_replace = os.replace

    def failing_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        renames.append(Path(dst).name)
        if Path(dst).name == "scene.xml":
            raise OSError(errno.EIO, "Input/output error")
        real_replace(src, dst)

    monkeypatch.setattr(module.os, "replace", failing_replace)
    with pytest.raises(InputError, match=r"out_dir .*: cannot write \(Input/output error\)"):
        export(tmp_path, default_design())
    monkeypatch.undo()
    assert renames[:2] == ["hexapod.xml", "scene.xml"]
    assert os.listdir(tmp_path) == ["hexapod.xml"]  # no temporaries, no backup, no scene
    assert (tmp_path / "hexapod.xml").read_text() == "old model"
    # Without an old file the first one is removed.
    new = tmp_path / "new"
    monkeypatch.setattr(module.os, "replace", failing_replace)
    with pytest.raises(InputError):
        export(new, default_design())
    monkeypatch.undo()
    assert not new.exists()


def test_drawn_sizes_scale_with_the_base_and_the_reference_keeps_its_numbers() -> None:
    """Capsules, plates and sites follow the base radius (a 50 mm hexapod is not hidden in
    2 cm capsules); the reference design keeps the reference sizes exactly."""
    reference = build_model(DESIGNS["default"])
    assert reference.geom("leg1_cylinder_geom").size[0] == 0.02
    assert reference.geom("base_plate").size[1] == 0.01
    assert reference.geom("platform_plate").size[1] == 0.01
    for design in DESIGNS.values():
        model = build_model(design)
        radius = float(np.max(np.linalg.norm(design.base_joints[:, :2], axis=1)))
        ratio = model.geom("leg1_cylinder_geom").size[0] / radius
        assert ratio == pytest.approx(0.04, rel=5e-3)
        assert model.site("leg1_top").size[0] / radius == pytest.approx(0.01, rel=5e-3)
        plate = model.geom("platform_plate").size
        assert plate[1] <= plate[0] / 33.0 + 1e-15  # a plate, not a block


def test_a_linked_model_is_written_through_the_link(tmp_path: Path) -> None:
    target = tmp_path / "elsewhere.xml"
    target.write_text("old")
    out = tmp_path / "out"
    out.mkdir()
    (out / "hexapod.xml").symlink_to(target)
    export(out, default_design())
    assert (out / "hexapod.xml").is_symlink() and "<mujoco" in target.read_text()
