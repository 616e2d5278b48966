"""`bench run --frame tracker --model 48`: a real machine's calibration rehearsed end to end.

The tracker stands somewhere in the room and sees a target at a hidden offset on the
platform; the legs carry hidden scale errors. Noise-free, identification gives back the
gauge-fixed parameters and both frames to round-off, validation (in the gauge base
frame) is at round-off, and the measurement files say the frame but carry none of it.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import main
from bench.recording import read_rows
from bench.run.config import RunConfig, derive_seeds
from bench.run.experiment import run_experiment
from bench.run.paths import RunPaths
from bench.run.result import RunResult
from bench.sim.gauge_truth import TruthInGauge
from calib.cli.main import main as calib_main
from calib.mechanism.design import default_design
from calib.mechanism.frames import transform_from_dict

NOISE_FREE: dict[str, Any] = {"noise_pos": 0.0, "noise_rot": 0.0}
REAL: dict[str, Any] = {"model": 48, "frame": "tracker", "scale_sigma": 0.02, "offset_sigma": 1e-3}


def _files(run: RunResult) -> RunPaths:
    """The files of a run saved to disk (the fixture's is)."""
    assert run.files is not None
    return run.files


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    rrd = tmp_path_factory.mktemp("tracker") / "run.rrd"
    return run_experiment(
        RunConfig(seed=5, poses=40, validation=10, recording=rrd, **NOISE_FREE, **REAL)
    )


def test_noise_free_recovers_gauge_fixed_parameters_and_frames(run: RunResult) -> None:
    assert np.max(np.abs(run.platform.true.leg_scales - 1)) > 5e-3  # scales really there
    result, truth = run.identification, run.truth
    assert truth.frames is not None and result.frames is not None
    # The bar is 1e-9 (m, rad, scale); measured ~2e-12. Round-off floor: the settle
    # tolerance (1e-13 m) through the chain condition number (~2e3 here).
    assert np.max(np.abs(result.theta - truth.design.to_theta(48))) <= 1e-10
    assert run.registration is not None and run.registration.marker_in_platform is not None
    for dp, angle in (run.registration.base_in_tracker, run.registration.marker_in_platform):
        assert dp <= 1e-10 and angle <= 1e-10
    assert np.max(np.abs(run.parameters.after)) <= 1e-10
    # Validation in the gauge base frame, (a) and (b): mm before, round-off after.
    for v in (run.fk, run.bench):
        assert v.before.max_abs[:3].max() > 1e-4, v.name
        assert v.after.max_abs[:3].max() <= 1e-11, v.name
        assert v.after.max_abs[3:].max() <= 1e-11, v.name


def test_truth_in_gauge_is_the_truth_seen_through_the_gauge(run: RunResult) -> None:
    """The gauge moves frames and poses together: the tracker sees the same readings."""
    from calib.mechanism.frames import platform_in_tracker
    from calib.mechanism.rotations import quat_to_matrix

    truth, frames = run.truth, run.platform.frames
    assert frames is not None and truth.frames is not None
    p, R = run.calibration.positions, quat_to_matrix(run.calibration.quaternions)
    seen = platform_in_tracker(frames, p, R)
    pg, Rg = truth.poses(p, R)
    again = platform_in_tracker(truth.frames, pg, Rg)
    assert np.allclose(seen[0], again[0], rtol=0, atol=1e-12)
    assert np.allclose(seen[1], again[1], rtol=0, atol=1e-12)
    back = truth.design_in_true_frames(truth.design)
    assert np.allclose(back.to_theta(48), run.platform.true.to_theta(48), rtol=0, atol=1e-12)
    base = TruthInGauge.of(run.platform.true, default_design(), None)
    assert base.design is run.platform.true and base.poses(p, R)[0] is p


def test_table_summary_and_result_carry_the_registration_and_scales(run: RunResult) -> None:
    assert "Registration error vs hidden truth (in the gauge)" in run.table
    assert "Leg-scale error vs hidden truth (6 parameters) [ppm]" in run.table
    summary = json.loads(_files(run).summary.read_text())
    reg = summary["figures"]["registration"]
    assert reg["position_unit"] == "mm" and reg["rotation_unit"] == "urad"
    assert run.registration is not None
    dp, angle = run.registration.base_in_tracker
    assert reg["base_in_tracker"] == {"position": dp * 1e3, "rotation": angle * 1e6}
    assert summary["figures"]["parameters"]["scales"]["unit"] == "ppm"
    assert summary["identification"]["frame"] == "tracker"
    assert summary["config"]["scale_sigma"] == 0.02 and summary["config"]["frame"] == "tracker"
    # The summary holds the truth (it is the bench's report); the seeds rebuild it.
    assert summary["seeds"]["frames"] == derive_seeds(5)["frames"]
    assert run.platform.frames is not None
    assert summary["truth"]["frames"] == run.platform.frames.to_dict()
    result = json.loads(_files(run).result.read_text())
    found = transform_from_dict(result["base_in_tracker"], "result", "base_in_tracker")
    assert run.identification.frames is not None
    assert np.allclose(found.position, run.identification.frames.base_in_tracker.position)
    assert len(result["leg_scales"]) == 6


def test_measurement_files_say_the_frame_and_hold_none_of_it(run: RunResult) -> None:
    meta = json.loads((_files(run).measurements.with_suffix(".meta.json")).read_text())
    assert meta["frame"] == "tracker"
    assert meta["tracker"]["location"] == [0.0, 0.0, 0.0]  # the tracker's own origin
    frames = run.platform.frames
    assert frames is not None
    secrets = np.concatenate(
        [np.abs(t.position.ravel()) for t in (frames.base_in_tracker, frames.marker_in_platform)]
        + [np.abs(t.quaternion) for t in (frames.base_in_tracker, frames.marker_in_platform)]
        + [run.platform.true.leg_scales]
    )
    for path in (_files(run).measurements, _files(run).measurements.with_suffix(".meta.json")):
        numbers = np.abs([float(x) for x in re.findall(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?",
                                                        path.read_text())])  # fmt: skip
        hit = np.isclose(numbers[:, None], secrets[None, :], rtol=1e-12, atol=0.0)
        assert not hit.any(), (path, numbers[hit.any(axis=1)])


def test_recording_shows_the_tracker_and_target_frames(run: RunResult) -> None:
    rows, _ = read_rows(_files(run).recording)
    for entity in (
        "/world/tracker_frame/true",
        "/world/tracker_frame/identified",
        "/world/platform/marker/true",
        "/world/platform/marker/identified",
        "/log/registration",
    ):
        assert rows[entity] == 1, entity
    # The readings are children of the true tracker frame, where they were taken.
    assert rows["/world/tracker_frame/true/measured"] == run.config.poses
    assert "/world/tracker" not in rows
    assert rows["/identify/registration/base_in_tracker_position_um"] == 1
    # The triads sit where the tracker stands and where the target is (float32 geometry);
    # noise-free, the identified ones moved back from the gauge coincide with the truth.
    from rerun.chunk import RrdReader

    frames = run.platform.frames
    assert frames is not None
    expected = {
        "/world/tracker_frame/true": frames.base_in_tracker.inverse().position,
        "/world/tracker_frame/identified": frames.base_in_tracker.inverse().position,
        "/world/platform/marker/true": frames.marker_in_platform.position,
        "/world/platform/marker/identified": frames.marker_in_platform.position,
    }
    for entity, position in expected.items():
        (chunk,) = RrdReader(_files(run).recording).stream().filter(content=entity)
        (translation,) = chunk.to_record_batch().column("Transform3D:translation").to_pylist()
        assert np.allclose(np.ravel(translation), position, rtol=0, atol=1e-6), entity


def test_calib_identify_reproduces_the_run_from_its_files(run: RunResult, tmp_path: Path) -> None:
    again = tmp_path / "again.json"
    argv = [
        "identify", "--nominal", str(_files(run).nominal),
        "--measurements", str(_files(run).measurements), "--out", str(again),
        "--model", "48", "--frame", "tracker",
    ]  # fmt: skip
    assert calib_main(argv, io.StringIO(), io.StringIO()) == 0
    first = json.loads(_files(run).result.read_text())
    second = json.loads(again.read_text())
    for key in ("base_joints", "platform_joints", "leg_offsets", "leg_scales", "iterations"):
        assert first[key] == second[key], key
    assert first["base_in_tracker"] == second["base_in_tracker"]


def test_cli_run_in_the_tracker_frame(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    argv = [
        "run", "--poses", "20", "--validation", "4", "--model", "48", "--frame", "tracker",
        "--scale-error", "0.01", "--save", str(tmp_path / "r.rrd"),
    ]  # fmt: skip
    assert main(argv, out, err) == 0, err.getvalue()
    text = out.getvalue()
    assert "identified 48 parameters (gls)" in text and "model adequacy" in text
    assert "Registration error" in text and "base_in_tracker" in text


def test_the_base_frame_run_reports_no_registration() -> None:
    r = run_experiment(RunConfig(seed=1, poses=12, validation=3, recording=None, **NOISE_FREE))
    assert r.registration is None and "registration" not in r.figures()
    assert "scales" not in r.figures()["parameters"] and "Registration" not in r.table
    assert r.measurements.metadata["frame"] == "base"
    assert r.truth.frames is None
