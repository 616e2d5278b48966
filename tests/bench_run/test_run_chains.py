"""`bench run --architecture pus|rss`: a noise-free run gives every after-calibration figure
<= 1e-9 (m, rad), its files reproduce through `calib identify`, and UPS-only options are
refused by name before anything is written. The recording draws the machine."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from bench.recording.readback import read_layout
from calib.cli.main import main as calib_main
from tests.rrd_read import rrd_column


def _run(argv: list[str], entry: object = main) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = entry(argv, out, err)  # type: ignore[operator]
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    ("kind", "model", "frame"),
    [("pus", "60", "base"), ("rss", "66", "base"), ("pus", "54", "tracker"),
     ("rss", "66", "tracker")],
)  # fmt: skip
def test_noise_free_run_is_exact_after_calibration(
    kind: str, model: str, frame: str, tmp_path: Path
) -> None:
    rrd = tmp_path / "run.rrd"
    code, out, err = _run(
        ["run", "--architecture", kind, "--model", model, "--poses", "30", "--validation",
         "8", "--seed", "2", "--noise-pos", "0", "--noise-rot", "0", "--save", str(rrd),
         "--frame", frame]
        + (["--scale-error", "1e-3"] if model == "60" else [])
    )  # fmt: skip
    assert code == 0, err
    assert not err  # no warning on exact data
    assert f"identified {model} parameters (gls)" in out
    assert f"wrote recording: {rrd}" in out
    # The scene draws the true rails or crank circles: six paths of the base-side joint,
    # through its position at q = 0.
    (paths,) = rrd_column(rrd, "/world/base/paths/true", "LineStrips3D:strips")
    (joints,) = rrd_column(rrd, "/world/base/joints/true", "Points3D:positions")
    assert len(paths) == 6
    for strip, joint in zip(paths, joints, strict=True):
        gap = np.min(np.linalg.norm(np.asarray(strip) - np.asarray(joint), axis=1))
        assert gap <= 1e-12  # a rail's end (q = 0 at the stroke's start), a circle's vertex
    ((table,),) = rrd_column(rrd, "/log/table", "TextLog:text")
    assert "Parameter error vs hidden truth" in table
    # The residual series are per chain (the actuator's, not a leg's).
    names = {view.name for view in read_layout(rrd)[0]}
    assert "residual per chain [µm] by pose" in names
    # As the UPS recording: error arrows of b_i, the axes and a_i, both steps; the
    # accuracy map; the parameter errors, after <= 1e-9 (SI) drawn x1e6.
    for step in ("errors", "errors_remaining"):
        for entity in (f"base/{step}/joints", f"base/{step}/axes", f"platform/{step}/joints"):
            (vectors,) = rrd_column(rrd, f"/world/{entity}", "Arrows3D:vectors")
            assert np.asarray(vectors).shape == (6, 3)
    (grid,) = rrd_column(rrd, "/accuracy/position/poses", "Points3D:positions")
    assert len(grid) > 0
    # The residual chart against the actuators: a marker per pose and chain.
    (markers,) = rrd_column(rrd, "/charts/leg_residuals/markers", "Points2D:positions")
    assert len(markers) == 30 * 6
    # The true machine at each calibration pose: its rods of the true rod lengths.
    rods = np.asarray(rrd_column(rrd, "/world/legs", "LineStrips3D:strips"), dtype=float)
    assert rods.shape == (30, 6, 2, 3)
    truth = json.loads((tmp_path / "run.truth.json").read_text())
    lengths = np.linalg.norm(rods[:, :, 1] - rods[:, :, 0], axis=2)
    np.testing.assert_allclose(lengths, np.broadcast_to(truth["rod_lengths"], (30, 6)), atol=1e-6)
    ((bars,),) = rrd_column(rrd, "/parameters/error_after_um", "BarChart:values")
    assert bars["shape"] == [int(model)]
    assert np.max(np.abs(bars["buffer"])) <= 1e-3
    summary = json.loads((tmp_path / "run.summary.json").read_text())
    assert summary["architecture"] == kind.upper() and summary["model"] == int(model)
    figures = summary["figures"]
    for name in ("fk", "bench"):
        for stat in ("max", "rms"):
            before = figures[name]["before"][stat]
            after = figures[name]["after"][stat]
            assert max(before.values()) > 1e-3  # the hidden errors show before (mm, rad)
            for key, value in after.items():
                limit = 1e-6 if key.endswith("_mm") else 1e-9  # 1e-9 m, 1e-9 rad
                assert value <= limit, (name, stat, key, value)
    if frame == "tracker":  # both frames to 1e-9 m and 1e-9 rad, in the gauge
        for name in ("base_in_tracker", "marker_in_platform"):
            assert figures["registration"][name]["position"] <= 1e-6  # mm
            assert figures["registration"][name]["rotation"] <= 1e-3  # urad
    for label, group in figures["parameters"].items():
        limit = 1e-3 if group["unit"] == "ppm" else 1e-6  # 1e-9 of m, rad and scale
        assert group["after"]["max"] <= limit, (label, group)
        assert group["before"]["max"] > 1e3 * limit
    # The files alone reproduce the result, byte for byte.
    again = tmp_path / "again.json"
    code, _, err = _run(
        ["identify", "--nominal", str(tmp_path / "run.nominal.json"), "--measurements",
         str(tmp_path / "run.csv"), "--out", str(again), "--model", model, "--frame", frame],
        calib_main,
    )  # fmt: skip
    assert code == 0, err
    assert again.read_bytes() == (tmp_path / "run.result.json").read_bytes()


@pytest.mark.parametrize(
    "option",
    [["--offset-error", "1e-3"], ["--terms", "thermal"], ["--gravity"], ["--payload", "5"]],
)
def test_ups_only_options_are_refused_by_name(option: list[str], tmp_path: Path) -> None:
    code, out, err = _run(
        ["run", "--architecture", "pus", "--save", str(tmp_path / "run.rrd"), *option]
    )
    assert code == 2 and not out
    assert err == f"error: {option[0]}: not supported with --architecture pus yet\n"
    assert not list(tmp_path.iterdir())


def test_a_chain_model_with_ups_is_refused(tmp_path: Path) -> None:
    code, _, err = _run(["run", "--model", "54", "--save", str(tmp_path / "run.rrd")])
    assert code == 2
    assert err.startswith("error: --model: 54 is a PUS or RSS model")
