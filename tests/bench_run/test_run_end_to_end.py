"""`python -m bench run`: the experiment end to end on the MuJoCo bench (fixed seeds)."""

from __future__ import annotations

import argparse
import io
import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import build_parser, main
from bench.recording import TIMELINES, read_rows
from bench.run.config import JOINT_SIGMA_NOTE, RunConfig, derive_seeds
from bench.run.experiment import run_experiment
from bench.run.result import RunResult
from bench.run.validation import AXES, Validation
from bench.sim.real import HiddenErrors, RealPlatform
from calib.cli.main import main as calib_main
from calib.mechanism.design import default_design
from calib.observations.poses import Measurements
from tests.rrd_read import rrd_column

REPO = Path(__file__).resolve().parents[2]


def _pooled_rms(errors: np.ndarray) -> tuple[float, float]:
    """RMS over poses and axes of the position [m] and rotation [rad] parts of (n, 6)."""
    return float(np.sqrt(np.mean(errors[:, :3] ** 2))), float(np.sqrt(np.mean(errors[:, 3:] ** 2)))


@pytest.fixture(scope="module")
def noise_free() -> RunResult:
    return run_experiment(
        RunConfig(seed=0, poses=30, validation=10, noise_pos=0.0, noise_rot=0.0, recording=None)
    )


@pytest.fixture(scope="module")
def default_noise() -> RunResult:
    return run_experiment(RunConfig(recording=None))


def test_noise_free_run_recovers_the_geometry_to_round_off(noise_free: RunResult) -> None:
    for v in (noise_free.fk, noise_free.bench):
        # Before: mm-level pose errors from the mm-level hidden joint errors.
        assert 1e-4 < v.before.max_abs[:3].max() < 2e-2, v.name
        assert 1e-4 < v.before.max_abs[3:].max() < 5e-2, v.name
        # After: round-off. The settle criterion closes loops and servo errors to 1e-13 m
        # and FK solves leg lengths to 1e-13 m; cond(J_x) of a few spreads that into the
        # pose, so 1e-12 m (1e-9 mm) and 1e-12 rad are the honest bounds.
        assert v.after.max_abs[:3].max() <= 1e-12, v.name
        assert v.after.max_abs[3:].max() <= 1e-12, v.name
    assert np.max(np.abs(noise_free.parameters.after)) <= 1e-10
    assert noise_free.identification.status == "converged"


def test_default_noise_brings_the_error_to_the_tracker_level(default_noise: RunResult) -> None:
    cfg = default_noise.config
    for v in (default_noise.fk, default_noise.bench):
        before_p, before_r = _pooled_rms(v.before.errors)
        after_p, after_r = _pooled_rms(v.after.errors)
        # At the tracker noise level: 50 poses average the per-pose noise down, so the
        # identified model predicts poses to better than one tracker sigma...
        assert cfg.noise_rot is not None  # resolved on construction
        assert after_p <= cfg.noise_pos, v.name
        assert after_r <= cfg.noise_rot, v.name
        # ...but not to round-off: the noise is really there.
        assert after_p > 1e-2 * cfg.noise_pos, v.name
        # And at least 100 times below the uncalibrated error.
        assert before_p >= 100 * after_p, v.name
        assert before_r >= 100 * after_r, v.name


def test_the_two_validations_are_mirror_images_before_calibration(
    default_noise: RunResult,
) -> None:
    # (a) is where the nominal model believes the truly-commanded platform is, (b) where
    # the nominally-commanded platform really goes: to first order in the geometric error
    # e, (a) = -J e and (b) = +J e. They differ at second order, relative ~ e / leg length
    # (mm over ~0.6 m), so 2 % of the largest error is a safe bound.
    a, b = default_noise.fk.before.errors, default_noise.bench.before.errors
    assert np.allclose(a, -b, rtol=0.0, atol=2e-2 * np.abs(a).max())
    assert not np.allclose(a, b, rtol=0.0, atol=2e-2 * np.abs(a).max())


def test_seeds_are_derived_and_reproducible() -> None:
    s0 = derive_seeds(0)
    assert s0 == derive_seeds(0)
    assert len(set(s0.values())) == len(s0)
    assert s0 != derive_seeds(1)


def _table_rows(text: str) -> list[list[float]]:
    rows = []
    for line in text.splitlines():
        if line.startswith(("before", "after")):
            rows.append([float(x) for x in line[12:].split()])
    return rows


def _figure_rows(figures: dict[str, object]) -> list[list[float]]:
    rows: list[list[float]] = []
    validation = figures["validation"]
    assert isinstance(validation, dict)
    for name in ("fk", "bench"):
        v = validation[name]
        for when in ("before", "after"):
            for stat in ("max", "rms"):
                keys = [f"{a}_{'mm' if k < 3 else 'rad'}" for k, a in enumerate(AXES)]
                rows.append([v[when][stat][key] for key in keys])
    params = figures["parameters"]
    assert isinstance(params, dict)
    rows += [[params[w]["max"], params[w]["rms"]] for w in ("before", "after")]
    return rows


def _leaves(obj: Any, key: str = "") -> list[tuple[str, Any]]:
    """(key path, value) of every leaf of a JSON object."""
    if isinstance(obj, dict):
        return [leaf for k, v in obj.items() for leaf in _leaves(v, f"{key}/{k}")]
    if isinstance(obj, list):
        return [leaf for i, v in enumerate(obj) for leaf in _leaves(v, f"{key}/{i}")]
    return [(key, obj)]


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _assert_measurement_files_hold_no_truth(csv: Path, meta: Path, summary: dict[str, Any]) -> None:
    """Neither the measurement CSV nor its metadata lets one rebuild the hidden truth.

    The truth is rebuilt here from the summary (which is meant to hold it), then looked
    for in the measurement files: the hidden-error and master seeds (the master expands
    into the hidden seed), the error model, and every true geometry coordinate that
    differs from the (public) nominal one.
    """
    seeds, cfg = summary["seeds"], summary["config"]
    errors = HiddenErrors(cfg["joint_sigma"], cfg["offset_sigma"])
    real = RealPlatform.from_seed(default_design(), seeds["hidden"], errors)
    true, nominal = real.true.to_theta(42), real.nominal.to_theta(42)
    secret_coords = true[true != nominal]
    assert secret_coords.size >= 36  # every joint coordinate carries an error
    leaves = _leaves(json.loads(meta.read_text()))
    for key, _ in leaves:
        assert not any(word in key for word in ("hidden", "true", "master")), key
    values = [v for _, v in leaves if isinstance(v, int | float) and not isinstance(v, bool)]
    for secret in (seeds["hidden"], seeds["master"]):
        assert secret not in values
    for sigma in (errors.joint_sigma, errors.offset_sigma):
        assert sigma == 0.0 or sigma not in values
    for path in (csv, meta):
        text = path.read_text()
        assert str(seeds["hidden"]) not in text, path
        numbers = np.array([float(x) for x in _NUMBER.findall(text)])
        # A leaked coordinate would be written at full float64 precision (repr), so an
        # equality to 1e-12 relative finds it; by chance, a few hundred measured values
        # against 36 windows 2e-12 wide (relative) match with probability ~1e-8.
        hit = np.isclose(numbers[:, None], secret_coords[None, :], rtol=1e-12, atol=0.0)
        assert not hit.any(), (path, numbers[hit.any(axis=1)])


def test_cli_run_writes_table_recording_summary_and_reproducible_inputs(tmp_path: Path) -> None:
    rrd = tmp_path / "out" / "exp.rrd"
    out, err = io.StringIO(), io.StringIO()
    code = main(["run", "--poses", "20", "--validation", "5", "--seed", "3", "--save", str(rrd)],
                out, err)  # fmt: skip
    assert code == 0, err.getvalue()
    text = out.getvalue()
    assert "Pose error, (a)" in text and "Pose error, (b)" in text
    assert "measuring calibration poses: 20/20 done" in err.getvalue()

    folder = rrd.parent
    assert sorted(p.name for p in folder.iterdir()) == [
        "exp.csv", "exp.meta.json", "exp.nominal.json", "exp.result.json", "exp.rrd",
        "exp.summary.json",
    ]  # fmt: skip
    summary = json.loads((folder / "exp.summary.json").read_text())
    # The printed table holds the summary's figures to its print precision (%.3e).
    printed, stored = _table_rows(text), _figure_rows(summary["figures"])
    assert len(printed) == len(stored) == 10
    for p_row, s_row in zip(printed, stored, strict=True):
        assert p_row == pytest.approx(s_row, rel=5e-4, abs=0.0)
    assert summary["seeds"] == {"master": 3, **derive_seeds(3)}
    _assert_measurement_files_hold_no_truth(folder / "exp.csv", folder / "exp.meta.json", summary)
    assert summary["config"]["poses"] == 20
    # The run's 3 mm default hidden joint error differs from the bench's 1 mm: said so.
    assert summary["config"]["joint_sigma"] == 3e-3
    assert summary["notes"] == [JOINT_SIGMA_NOTE]
    assert "3 mm" in JOINT_SIGMA_NOTE and "1 mm" in JOINT_SIGMA_NOTE

    # The recording holds what the run logged: entities, rows and timelines.
    rows, timelines = read_rows(rrd)
    assert rows == summary["recording_rows"]
    assert set(TIMELINES) <= timelines
    assert rows["/world/legs"] == 20 + 5
    assert rows["/world/tracker"] == 20
    assert rows["/identify/residual_rms_um"] == summary["identification"]["iterations"]
    for entity in ("/world/base/joints/nominal", "/world/base/joints/true",
                   "/world/base/joints/identified", "/world/validation_fk/after",
                   "/log/table", "/log/config", "/parameters/error_after_um"):  # fmt: skip
        assert rows[entity] == 1, entity

    # The written measurements reproduce the identification through `python -m calib`.
    again = tmp_path / "again.json"
    code = calib_main(
        ["identify", "--nominal", str(folder / "exp.nominal.json"),
         "--measurements", str(folder / "exp.csv"), "--out", str(again)],
        io.StringIO(), io.StringIO(),
    )  # fmt: skip
    assert code == 0
    first = json.loads((folder / "exp.result.json").read_text())
    second = json.loads(again.read_text())
    for key in ("base_joints", "platform_joints", "leg_offsets", "iterations", "residual_rms"):
        assert first[key] == second[key], key


def test_recording_holds_the_scene_series_and_log_of_the_run(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from bench.recording import magnification
    from calib.mechanism.rotations import quat_to_matrix

    rrd = tmp_path / "exp.rrd"
    n, m = 12, 4
    r = run_experiment(RunConfig(seed=2, poses=n, validation=m, recording=rrd))
    rows, _ = read_rows(rrd)
    assert rows == r.recording_rows
    # Per-entity timelines: the scene moves on pose and sim_time, identification on
    # iteration.
    per_entity: dict[str, set[str]] = {}
    for chunk in RrdReader(rrd).stream():
        per_entity.setdefault(chunk.entity_path, set()).update(chunk.timeline_names)
    for entity in ("/world/legs", "/world/platform", "/world/tracker"):
        assert {"pose", "sim_time"} <= per_entity[entity], entity
    assert "iteration" in per_entity["/identify/residual_rms_um"]
    assert "pose" in per_entity["/residuals/legs_um"]

    # The legs move through the measurement: one row of six strips b_i -> p + R a_i per
    # pose, calibration poses 0..n-1 then validation poses, on a growing bench clock.
    assert rrd_column(rrd, "/world/legs", "pose") == list(range(n + m))
    clock = rrd_column(rrd, "/world/legs", "sim_time")
    assert all(b > a for a, b in itertools.pairwise(clock))
    strips = np.array(rrd_column(rrd, "/world/legs", "LineStrips3D:strips"))
    assert strips.shape == (n + m, 6, 2, 3)
    true = r.platform.true
    R = quat_to_matrix(r.calibration.quaternions)
    tops = r.calibration.positions[:, None, :] + np.einsum("njk,ik->nij", R, true.platform_joints)
    # Geometry is stored as float32: 6e-8 relative on metre-scale coordinates.
    assert np.allclose(strips[:n, :, 1], tops, rtol=0, atol=1e-6)
    assert np.allclose(strips[:n, :, 0], true.base_joints[None], rtol=0, atol=1e-6)
    # Tracker readings, one per calibration pose, at the measured (noisy) positions.
    translations = np.array(rrd_column(rrd, "/world/tracker", "Transform3D:translation"))
    translations = translations.reshape(-1, 3)
    assert isinstance(r.measurements, Measurements)
    assert np.allclose(translations, r.measurements.positions, rtol=0, atol=1e-6)
    # Joint centres of all three designs.
    for name, design in (("nominal", r.platform.nominal), ("true", true),
                         ("identified", r.identification.design)):  # fmt: skip
        (points,) = rrd_column(rrd, f"/world/base/joints/{name}", "Points3D:positions")
        assert np.allclose(points, design.base_joints, rtol=0, atol=1e-6), name
    # Error arrows carry their magnification in the label.
    # No payload, none drawn.
    assert rrd_column(rrd, "/world/platform/payload", "Ellipsoids3D:centers") == []
    (labels,) = rrd_column(rrd, "/world/validation_bench/before", "Arrows3D:labels")
    factor = magnification(r.bench.before.errors[:, :3])
    assert isinstance(labels, list) and labels[0] == f"bench before x{factor:g}"
    # Micrometre-level series are float64 Scalars, exactly what the identification traced.
    rms = [v[0] for v in rrd_column(rrd, "/identify/residual_rms_um", "Scalars:scalars")]
    assert rms == [t.residual_rms * 1e6 for t in r.identification.trace]
    after_x = rrd_column(rrd, "/validation/fk/after/position_mm", "Scalars:scalars")
    assert [v[0] for v in after_x] == list(r.fk.after.errors[:, 0] * 1e3)
    # The text log holds the configuration (with the joint-error note) and the table.
    assert rrd_column(rrd, "/log/table", "TextLog:text") == [[r.table]]
    ((config,),) = rrd_column(rrd, "/log/config", "TextLog:text")
    assert isinstance(config, str) and JOINT_SIGMA_NOTE in config


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--poses", "3"], "--poses: need at least 7"),
        (
            ["--poses", "7", "--model", "48"],
            "--poses: need at least 9 calibration poses for model 48",
        ),
        (["--model", "40"], "argument --model: invalid choice: 40"),
        (["--frame", "room"], "argument --frame: invalid choice: 'room'"),
        (["--scale-error", "0.5"], "argument --scale-error: at most 0.1"),
        (["--scale-error", "-0.01"], "argument --scale-error: must be a finite number >= 0"),
        (["--method", "nope"], "argument --method: invalid choice: 'nope'"),
        (["--save", "x.txt"], "--save: expected a .rrd"),
        (["--summary", "x.txt"], "--summary: expected a .json file name, got 'x.txt'"),
    ],
)
def test_cli_user_errors_exit_2_with_one_line_and_no_files(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out, err = io.StringIO(), io.StringIO()
    save = [] if "--save" in args else ["--save", str(tmp_path / "r.rrd")]  # an option once
    argv = ["run", *save, *args]
    assert main(argv, out, err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_help_states_the_default_hidden_joint_error() -> None:
    out = io.StringIO()
    assert main(["run", "--help"], out, io.StringIO()) == 0
    # argparse re-wraps the text (also at hyphens): compare without whitespace.
    assert "".join(JOINT_SIGMA_NOTE.split()) in "".join(out.getvalue().split())


def _options(command: str) -> list[argparse.Action]:
    """The options of one `python -m bench` subcommand (without -h)."""
    parser = build_parser(io.StringIO(), io.StringIO())
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [a for a in sub.choices[command]._actions if a.option_strings and a.dest != "help"]


def test_help_says_what_each_option_means() -> None:
    out = io.StringIO()
    assert main(["run", "--help"], out, io.StringIO()) == 0
    text = " ".join(out.getvalue().split())
    assert (
        "36, the joint centres a_i, b_i; 42, also the leg offsets L0_i; 48, also the leg "
        "scales s_i; PUS 54 (joints, rails, rods) or 60 (and drive scales), RSS 66 "
        "(default: 36, 54, 66 by the architecture)"
    ) in text
    assert "0.01 is 1 %, at most 0.1" in text
    for action in _options("run"):
        assert action.help, action.option_strings
        if action.default is not None:
            assert "default" in action.help, action.option_strings


def test_cli_rejects_bad_numbers_through_argparse() -> None:
    err = io.StringIO()
    assert main(["run", "--noise-pos", "-1"], io.StringIO(), err) == 2
    assert "must be a finite number >= 0" in err.getvalue()


def test_python_m_bench_run_as_a_new_user(tmp_path: Path) -> None:
    """The README's main command runs `python -m bench run` with defaults from a fresh folder."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "bench", "run"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Parameter error vs hidden truth" in proc.stdout
    assert (tmp_path / "recordings" / "run.rrd").stat().st_size > 0
    summary = json.loads((tmp_path / "recordings" / "run.summary.json").read_text())
    assert summary["config"] == RunConfig().to_dict()


def test_validation_titles_name_the_method(default_noise: RunResult) -> None:
    assert isinstance(default_noise.fk, Validation)
    assert default_noise.fk.name == "fk" and default_noise.bench.name == "bench"


def test_validation_poses_the_identified_model_cannot_command_are_left_out() -> None:
    """Seed 11: the identified commands of validation pose 9 leave the stroke by 0.4 mm
    (the poses are sampled inside it by the nominal IK): left out of both validations and
    said so, instead of failing the run."""
    r = run_experiment(RunConfig(seed=11, poses=40, validation=10, recording=None))
    assert r.validation_left_out == (9,)
    assert r.fk.before.errors.shape[0] == r.bench.after.errors.shape[0] == 9
    assert "validation poses 9 (of 0..9) left out" in r.table
    assert r.summary()["bench"]["validation_left_out"] == [9]


def test_a_run_records_the_workspace_accuracy_map_of_its_identified_model(tmp_path: Path) -> None:
    from bench.recording.accuracy import workspace_accuracy
    from bench.recording.readback import layout_problems, shown_entities

    rrd = tmp_path / "acc.rrd"
    r = run_experiment(RunConfig(seed=3, poses=12, validation=4, recording=rrd))
    p, position_std, _ = workspace_accuracy(
        r.identification.design, r.identification.covariance, 36, r.config.workspace.translation
    )
    labels = rrd_column(rrd, "/accuracy/position/poses", "Points3D:labels")
    assert len(labels) == 1 and len(labels[0]) == p.shape[0]
    # The label of each grid point is its predicted position std in um (3 digits).
    assert labels[0][0] == f"{position_std[0] * 1e6:.3g} µm"
    shown = {e for entities in shown_entities(rrd).values() for e in entities}
    assert any(e.startswith("/accuracy/position") for e in shown)
    assert layout_problems(rrd) == []
