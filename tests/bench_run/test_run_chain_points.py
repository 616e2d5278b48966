"""`bench run --architecture pus|rss --tracker points`: a laser tracker following reflectors
on a PUS or RSS machine. Noise-free, every after-calibration figure is <= 1e-9 (m, rad):
the poses by FK and on the bench, every chain parameter, the reflectors and the tracker
frame against the truth in the gauge; the files reproduce the result through `calib
identify`; the recording draws the reflectors and the readings; too few poses and
reflector options without the point tracker are refused before any work."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from calib.cli.main import main as calib_main
from tests.chain_campaigns import run_main
from tests.rrd_read import rrd_column


@pytest.mark.parametrize(
    ("kind", "model", "frame", "targets"),
    [
        ("pus", "54", "base", "1"),
        ("pus", "60", "tracker", "3"),
        ("rss", "66", "base", "2"),
        ("rss", "66", "tracker", "3"),
    ],
)
def test_noise_free_point_run_is_exact_after_calibration(
    kind: str, model: str, frame: str, targets: str, tmp_path: Path
) -> None:
    rrd = tmp_path / "run.rrd"
    code, out, err = run_main(
        main, "run", "--architecture", kind, "--model", model, "--tracker", "points",
        "--targets", targets, "--frame", frame, "--poses", "30", "--validation", "6",
        "--seed", "1", "--noise-pos", "0", "--save", str(rrd),
        *(["--scale-error", "1e-3"] if model == "60" else []),
    )  # fmt: skip
    assert code == 0, err
    assert not err  # no warning on exact data
    assert f"identified {model} parameters (gls)" in out
    summary = json.loads((tmp_path / "run.summary.json").read_text())
    assert summary["tracker"] == "points" and summary["model"] == int(model)
    figures = summary["figures"]
    for name in ("fk", "bench"):
        for stat in ("max", "rms"):
            assert max(figures[name]["before"][stat].values()) > 1e-3  # the hidden errors
            for key, value in figures[name]["after"][stat].items():
                limit = 1e-6 if key.endswith("_mm") else 1e-9  # 1e-9 m, 1e-9 rad
                assert value <= limit, (name, stat, key, value)
    for label, group in figures["parameters"].items():
        limit = 1e-3 if group["unit"] == "ppm" else 1e-6  # 1e-9 of m, rad and scale
        assert group["after"]["max"] <= limit, (label, group)
        assert group["before"]["max"] > 1e3 * limit
    reflectors = figures["targets"]["targets"]
    assert len(reflectors) == int(targets)
    for t in reflectors:  # mm: the nominal 3 mm off, the identified to 1e-9 m
        assert t["before"] > 0.1 and t["after"] <= 1e-6, t
    if frame == "tracker":
        tracker = figures["registration"]["base_in_tracker"]
        assert tracker["position"] <= 1e-6 and tracker["rotation"] <= 1e-3  # mm, urad
        assert "marker_in_platform" not in figures["registration"]  # no target frame
    else:
        assert "registration" not in figures
    header = (tmp_path / "run.csv").read_text().splitlines()[0]
    assert header.startswith("x1,y1,z1,") and header.endswith("q1,q2,q3,q4,q5,q6")
    nominal = json.loads((tmp_path / "run.nominal.json").read_text())
    assert nominal["architecture"] == kind.upper() and len(nominal["targets"]) == int(targets)
    # The recording: the reflectors nominal, true, identified, and each pose's readings.
    for name in ("nominal", "true", "identified"):
        (points,) = rrd_column(rrd, f"/world/platform/targets/{name}", "Points3D:positions")
        assert np.asarray(points).shape == (int(targets), 3)
    (cloud,) = rrd_column(rrd, "/world/points_all", "Points3D:positions")
    assert np.asarray(cloud).shape == (30 * int(targets), 3)
    # The files alone reproduce the result, byte for byte.
    again = tmp_path / "again.json"
    code, _, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "run.nominal.json"),
        "--measurements", str(tmp_path / "run.csv"), "--out", str(again), "--model", model,
        "--frame", frame,
    )  # fmt: skip
    assert code == 0, err
    assert again.read_bytes() == (tmp_path / "run.result.json").read_bytes()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--tracker", "points", "--poses", "12"],
            "error: --poses: model 54 with 1 target(s) in the base frame needs at least 18 "
            "calibration poses",
        ),
        (["--targets", "2"], "error: --targets: only a point tracker has reflectors"),
        (["--tracker", "points", "--method", "paper"], "error: --method: paper needs full poses"),
    ],
)
def test_point_options_are_checked_before_any_work(
    argv: list[str], message: str, tmp_path: Path
) -> None:
    code, out, err = run_main(
        main, "run", "--architecture", "pus", "--save", str(tmp_path / "run.rrd"), *argv
    )
    assert code == 2 and not out
    assert err.startswith(message) and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())
