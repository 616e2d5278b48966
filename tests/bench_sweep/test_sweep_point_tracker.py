"""`bench sweep --tracker points`: GLS from reflector positions against the point bound.

One reflector read in the base frame (the platform frame is then the gauge) and three in
the tracker's own frame with noise growing with range: the gauge-fixed parameters' errors
must follow the gauge-fixed Cramer-Rao bound of point data (calib.statistics.fisher), and the
z-scores from the reported std must be standard. Analytic scenes (the trials are the
cost); the MuJoCo scene's points are checked against the analytic ones apart.
"""

from __future__ import annotations

import dataclasses
import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import main
from bench.sim.gauge_truth import TruthInGauge
from bench.sweep.executors import LocalExecutor
from bench.sweep.experiment import SweepConfig, make_scene, run_sweep
from calib.mechanism.design import default_design
from calib.mechanism.rotations import quat_to_matrix
from calib.statistics.fisher import point_cramer_rao_bound
from tests.monte_carlo import mean_square_band

TRIALS = 120
CASES: dict[str, dict[str, Any]] = {
    "1 target, base frame": {"targets": 1, "frame": "base"},
    "3 targets, tracker frame, range noise": {
        "targets": 3, "frame": "tracker", "distance_coefficient": 3e-6,
    },
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_gls_from_points_attains_the_gauge_fixed_point_bound(case: str, tmp_path: Path) -> None:
    config = SweepConfig(
        sigma_positions=(1e-5,), trials=TRIALS, poses=(40,), simulator="analytic",
        tracker="points", **CASES[case],
    )  # fmt: skip
    pool = LocalExecutor(2)
    try:
        outcome = run_sweep(config, tmp_path, pool, chunk=15)
    finally:
        pool.close()
    assert outcome.rows is not None
    (row,) = outcome.rows  # GLS alone: the paper's method needs full poses
    assert row.estimator == "gls" and row.sigma_rotation is None
    scene = make_scene(config, 0, 0)  # the scene the sweep simulated
    assert scene.targets is not None
    nominal = default_design()
    truth = TruthInGauge.of(scene.true, nominal, scene.frames, scene.targets.true)
    assert truth.targets is not None
    p, R = truth.poses(scene.positions, quat_to_matrix(scene.quaternions))
    tb = None if truth.frames is None else truth.frames.base_in_tracker
    crb = point_cramer_rao_bound(
        truth.design, truth.targets, p, R, config.point_noise(0), 36, tb, nominal
    )
    assert np.isclose(row.bound_std, np.sqrt(np.trace(crb) / 36), rtol=1e-9)
    assert row.predicted_std == row.bound_std
    d = 1 / np.sqrt(np.diag(crb))
    # Errors are N(0, CRB) to first order: the mean squares within 4 sd of their
    # expectation, the band from the trial count and this scene's bound.
    assert abs(row.ratio**2 - 1) < mean_square_band(crb, TRIALS), row
    assert abs(row.z_rms**2 - 1) < mean_square_band(crb * d[:, None] * d, TRIALS), row
    assert row.converged_fraction == 1.0


def test_mujoco_point_scene_reads_what_the_analytic_one_computes() -> None:
    config = SweepConfig(
        sigma_positions=(1e-6,), poses=(9,), validation_poses=2, tracker="points", targets=2,
        frame="tracker", model=48, scale_sigma=0.01,
    )  # fmt: skip
    scene = make_scene(config, 0, 0)
    assert scene.targets is not None and scene.frames is not None
    assert scene.measured_points is not None
    c = scene.targets.true
    R = quat_to_matrix(scene.quaternions)
    world = np.einsum("nab,kb->nka", R, c) + scene.positions[:, None]
    expected = scene.frames.base_in_tracker.apply(world)
    assert np.max(np.abs(scene.measured_points - expected)) <= 1e-12
    analytic = make_scene(dataclasses.replace(config, simulator="analytic"), 0, 0)
    assert analytic.targets is not None
    assert np.array_equal(analytic.targets.nominal, scene.targets.nominal)


def test_a_pose_sweeps_digest_does_not_see_the_point_options() -> None:
    plain = SweepConfig(sigma_positions=(1e-6,))
    assert "tracker" not in plain.to_dict() and "targets" not in plain.to_dict()
    points = dataclasses.replace(plain, tracker="points")
    assert points.to_dict()["tracker"] == "points" and points.digest() != plain.digest()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tracker", "points", "--targets", "0"], "argument --targets: must be >= 1"),
        (
            ["--tracker", "points", "--rot-per-pos", "5"],
            "--rot-per-pos: a point tracker measures no orientation",
        ),
        (["--noise-dist", "1e-6"], "--noise-dist: the pose tracker's weighting"),
        (["--target-error", "1e-3"], "--target-error: only a point tracker has reflectors"),
        (
            ["--tracker", "points", "--frame", "tracker", "--model", "48", "--poses", "14"],
            "--poses: each count must be >= 16",
        ),
    ],
)
def test_bad_point_sweep_options_exit_2_with_one_line(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out, err = io.StringIO(), io.StringIO()
    argv = ["sweep", "--out", str(tmp_path / "s"), "--noise-pos", "1e-6", *args]
    assert main(argv, out, err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not (tmp_path / "s").exists()
