"""`bench run --tracker points`: a laser tracker with reflectors rehearsed end to end.

The tracker stands somewhere in the room and reads one or three reflectors at hidden
positions on the platform (their nominal positions a few mm off); the legs carry hidden
scale errors. Noise-free, identification through calib.estimation.point_procedure gives back the
gauge-fixed parameters, base_in_tracker and the targets to round-off; the files hold
what a real machine's would (the nominal targets, never the true ones), and
`calib identify` reproduces the run from them.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import main
from bench.recording import read_rows
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from bench.run.paths import RunPaths
from bench.run.result import RunResult
from calib.cli.main import main as calib_main
from calib.observations.points import PointMeasurements

REAL: dict[str, Any] = {
    "model": 48, "frame": "tracker", "scale_sigma": 0.02, "offset_sigma": 1e-3,
    "tracker": "points", "noise_pos": 0.0,
}  # fmt: skip


def _files(run: RunResult) -> RunPaths:
    """The files of a run saved to disk (the fixture's is)."""
    assert run.files is not None
    return run.files


@pytest.fixture(scope="module", params=[1, 3], ids=["1 target", "3 targets"])
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    rrd = tmp_path_factory.mktemp("points") / "run.rrd"
    config = RunConfig(seed=5, poses=30, validation=6, targets=request.param, recording=rrd, **REAL)
    return run_experiment(config)


def test_noise_free_recovers_parameters_frame_and_targets(run: RunResult) -> None:
    result, truth = run.identification, run.truth
    assert isinstance(run.measurements, PointMeasurements)
    assert run.measurements.points.shape == (30, run.config.targets, 3)
    assert result.targets is not None and truth.targets is not None and result.frames is not None
    assert truth.frames is not None and run.platform.targets is not None
    # The bar is 1e-9 (m, rad, scale); measured 4e-12 to 9e-12. Round-off floor: the
    # settle tolerance (1e-13 m) through the condition number (~5e3 here).
    assert np.max(np.abs(result.theta - truth.design.to_theta(48))) <= 1e-9
    assert np.max(np.abs(result.targets - truth.targets)) <= 1e-9
    assert run.registration is not None and run.registration.marker_in_platform is None
    dp, angle = run.registration.base_in_tracker
    assert dp <= 1e-9 and angle <= 1e-9
    # The gauge moves the targets with the platform frame: the truth is H c, not c.
    assert np.max(np.abs(truth.targets - truth.H.apply(run.platform.targets.true))) == 0
    assert np.max(np.abs(truth.targets - run.platform.targets.true)) > 1e-5
    assert run.targets is not None
    assert np.all(np.linalg.norm(run.targets.before, axis=1) > 1e-4)  # a few mm off before
    for v in (run.fk, run.bench):
        assert v.before.max_abs[:3].max() > 1e-4, v.name
        assert v.after.max_abs.max() <= 1e-10, v.name


def test_table_and_summary_show_the_targets_and_the_registration(run: RunResult) -> None:
    assert "Target error vs hidden truth (in the gauge) [mm]" in run.table
    assert "base_in_tracker" in run.table and "marker_in_platform" not in run.table
    assert run.targets is not None
    summary = json.loads(_files(run).summary.read_text())
    figures = summary["figures"]["targets"]
    assert figures["unit"] == "mm" and len(figures["targets"]) == run.config.targets
    (_, before, after, _) = run.targets.rows()[0]
    assert figures["targets"][0]["before"] == before * 1e3
    assert figures["targets"][0]["after"] == after * 1e3
    assert set(summary["figures"]["registration"]) == {
        "position_unit", "rotation_unit", "base_in_tracker"
    }  # fmt: skip
    assert summary["identification"]["tracker"] == "points"
    assert run.platform.targets is not None
    assert summary["truth"]["targets"] == run.platform.targets.true.tolist()
    assert "marker_in_platform" not in summary["truth"]["frames"]
    assert summary["config"]["targets"] == run.config.targets


def test_files_hold_the_nominal_targets_and_no_truth(run: RunResult) -> None:
    assert run.platform.targets is not None and run.platform.frames is not None
    nominal = json.loads(_files(run).nominal.read_text())
    assert nominal["targets"] == run.platform.targets.nominal.tolist()
    header = _files(run).measurements.read_text().splitlines()[0]
    assert header.startswith("x1,y1,z1,") and "qw" not in header
    meta = json.loads(_files(run).measurements.with_suffix(".meta.json").read_text())
    assert meta["frame"] == "tracker" and "point_tracker" in meta
    text = _files(run).measurements.with_suffix(".meta.json").read_text()
    for secret in [*run.platform.targets.true.ravel(), *run.platform.true.leg_scales]:
        assert repr(float(secret)) not in text
    result = json.loads(_files(run).result.read_text())
    assert run.identification.targets is not None
    assert np.array_equal(result["targets"], run.identification.targets)
    assert "marker_in_platform" not in result


def test_calib_identify_reproduces_the_run_from_its_files(run: RunResult, tmp_path: Path) -> None:
    again = tmp_path / "again.json"
    argv = [
        "identify", "--nominal", str(_files(run).nominal),
        "--measurements", str(_files(run).measurements), "--out", str(again),
        "--model", "48", "--frame", "tracker",
    ]  # fmt: skip
    assert calib_main(argv, io.StringIO(), io.StringIO()) == 0
    first, second = (json.loads(p.read_text()) for p in (_files(run).result, again))
    for key in ("base_joints", "platform_joints", "leg_scales", "targets", "base_in_tracker"):
        assert first[key] == second[key], key


def test_recording_shows_the_points_and_the_targets(run: RunResult) -> None:
    rows, _ = read_rows(_files(run).recording)
    n = run.config.poses
    assert rows["/world/tracker_frame/true/points"] == n  # each pose's readings
    assert rows["/world/tracker_frame/true/points_all"] == 1  # the cloud
    for name in ("nominal", "true", "identified", "errors"):
        assert rows[f"/world/platform/targets/{name}"] == 1, name
    assert rows["/log/targets"] == 1 and rows["/identify/targets/target_1_error_um"] == 2
    assert rows["/residuals/points_um"] == n + 1
    assert "/world/platform/marker/true" not in rows and "/world/tracker" not in rows
    from rerun.chunk import RrdReader

    assert run.platform.targets is not None and run.identification.targets is not None
    (chunk,) = (
        RrdReader(_files(run).recording)
        .stream()
        .filter(content="/world/platform/targets/identified")
    )
    (positions,) = chunk.to_record_batch().column("Points3D:positions").to_pylist()
    # Moved back from the gauge onto the true platform (float32 geometry): on the truth.
    assert np.allclose(np.reshape(positions, (-1, 3)), run.platform.targets.true, atol=1e-6)
    (cloud,) = (
        RrdReader(_files(run).recording)
        .stream()
        .filter(content="/world/tracker_frame/true/points_all")
    )
    (points,) = cloud.to_record_batch().column("Points3D:positions").to_pylist()
    assert isinstance(run.measurements, PointMeasurements)
    assert np.allclose(
        np.reshape(points, (-1, 3)), run.measurements.points.reshape(-1, 3), atol=1e-6
    )


def test_points_in_the_base_frame_fix_the_base_but_not_the_platform_frame() -> None:
    r = run_experiment(
        RunConfig(seed=2, poses=20, validation=3, recording=None, targets=2,
                  **{**REAL, "frame": "base"})
    )  # fmt: skip
    assert r.registration is None and r.truth.frames is None
    assert np.array_equal(r.truth.G.position, np.zeros(3))  # the base frame is measured
    assert np.max(np.abs(r.truth.H.position)) > 1e-6  # the platform frame is a gauge
    assert r.identification.targets is not None and r.truth.targets is not None
    assert np.max(np.abs(r.identification.theta - r.truth.design.to_theta(48))) <= 1e-9
    assert np.max(np.abs(r.identification.targets - r.truth.targets)) <= 1e-9
    assert r.fk.after.max_abs.max() <= 1e-10


def test_cli_run_with_a_noisy_point_tracker(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    argv = [
        "run", "--tracker", "points", "--targets", "2", "--frame", "tracker", "--poses", "20",
        "--validation", "3", "--noise-pos", "1e-5", "--noise-dist", "2e-6",
        "--save", str(tmp_path / "r.rrd"),
    ]  # fmt: skip
    assert main(argv, out, err) == 0, err.getvalue()
    text = out.getvalue()
    assert "identified 36 parameters (gls) from 20 poses" in text
    assert "noise from metadata: point sigma 10 um + 2 um/m of range" in text
    assert "Target error vs hidden truth" in text
    meta = json.loads((tmp_path / "r.meta.json").read_text())
    assert meta["point_noise"] == {
        "sigma_point": 1e-5, "distance_coefficient": 2e-6, "sigma_encoder": 0.0
    }  # fmt: skip


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tracker", "points", "--targets", "0"], "argument --targets: must be >= 1"),
        (["--tracker", "laser"], "argument --tracker: invalid choice: 'laser'"),
        (
            ["--tracker", "points", "--method", "paper"],
            "--method: 'paper' needs full poses (the inverse-kinematic residual); --tracker "
            "points takes gls or gls-robust",
        ),
        (
            ["--tracker", "points", "--noise-rot", "1e-5"],
            "--noise-rot: a point tracker measures no orientation; leave it unset",
        ),
        (["--noise-dist", "1e-6"], "--noise-dist: the pose tracker's weighting does not model"),
        (
            ["--tracker", "points", "--frame", "tracker", "--model", "48", "--poses", "14"],
            "--poses: need at least 16 calibration poses for model 48 and 1 target(s)",
        ),
        (["--tracker", "points", "--target-error", "-1"], "argument --target-error: must be"),
        (
            ["--targets", "3"],
            "--targets: only a point tracker has reflectors; add --tracker points",
        ),
    ],
)
def test_bad_point_options_exit_2_with_one_line_and_no_files(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out, err = io.StringIO(), io.StringIO()
    assert main(["run", "--save", str(tmp_path / "r.rrd"), *args], out, err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert list(tmp_path.iterdir()) == []
