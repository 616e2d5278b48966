"""`bench sweep --frame tracker --model 48`: the gauge-fixed parameters against their bound.

The tracker stands somewhere in the room (hidden frames, drawn per draw) and the machine
has hidden leg-scale errors; GLS identifies geometry and both frames jointly, and its
errors against the truth in the same gauge must follow the gauge-fixed Cramer-Rao bound
`U (U^T F U)^-1 U^T`. Analytic scenes (the trials are the cost, ~20 s on 2 cores); the
MuJoCo scene is checked against the analytic kinematics apart.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.sim.gauge_truth import TruthInGauge
from bench.sweep.executors import LocalExecutor
from bench.sweep.experiment import SweepConfig, make_scene, run_sweep
from calib.mechanism.design import default_design
from calib.mechanism.frames import platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.statistics.fisher import cramer_rao_bound
from mjcf.physical import true_displacements
from tests.monte_carlo import mean_square_band

TRIALS = 150
LEVELS = (1e-6, 1e-4)
REAL: dict[str, Any] = {"model": 48, "frame": "tracker", "scale_sigma": 0.01, "offset_sigma": 1e-3}


@pytest.mark.slow
def test_gls_attains_the_gauge_fixed_bound_with_frames_and_scales(tmp_path: Path) -> None:
    config = SweepConfig(
        sigma_positions=LEVELS, trials=TRIALS, poses=(60,), simulator="analytic", **REAL
    )
    pool = LocalExecutor(2)
    try:
        outcome = run_sweep(config, tmp_path, pool, chunk=15)
    finally:
        pool.close()
    assert outcome.rows is not None
    rows = {(r.sigma_position, r.estimator): r for r in outcome.rows}
    scene = make_scene(config, 0, 0)  # the scene the sweep simulated
    nominal = default_design()
    truth = TruthInGauge.of(scene.true, nominal, scene.frames)
    p, R = truth.poses(scene.positions, quat_to_matrix(scene.quaternions))
    for level, sigma in enumerate(LEVELS):
        gls, paper = rows[(sigma, "gls")], rows[(sigma, "paper")]
        crb = cramer_rao_bound(truth.design, p, R, config.noise(level), 48, truth.frames, nominal)
        d = 1 / np.sqrt(np.diag(crb))
        corr = crb * d[:, None] * d[None, :]
        # The table's bound is this one (joints and offsets [m], scales [-] apart).
        assert np.isclose(gls.bound_std, np.sqrt(np.trace(crb[:42, :42]) / 42), rtol=1e-9)
        assert gls.scale_bound_std is not None and gls.scale_ratio is not None
        assert np.isclose(gls.scale_bound_std, np.sqrt(np.trace(crb[42:, 42:]) / 6), rtol=1e-9)
        # GLS errors are N(0, CRB) to first order: each mean square within 4 sd of its
        # expectation (the band from the trial count and this scene's bound).
        assert abs(gls.ratio**2 - 1) < mean_square_band(crb[:42, :42], TRIALS), gls
        assert abs(gls.scale_ratio**2 - 1) < mean_square_band(crb[42:, 42:], TRIALS), gls
        assert abs(gls.z_rms**2 - 1) < mean_square_band(corr, TRIALS), gls
        assert gls.converged_fraction == paper.converged_fraction == 1.0
        # The paper's method (frames registered in alternation) is not efficient.
        assert paper.ratio > gls.ratio
        assert paper.predicted_std is None and gls.predicted_std == gls.bound_std
    csv = (tmp_path / "sweep.csv").read_text().splitlines()
    assert csv[0].endswith("scale_rmse,scale_bound_std,scale_ratio")
    assert ",paper," in csv[1] and ",," in csv[1]  # the paper's null prediction: empty cells


def test_mujoco_tracker_scene_reads_the_target_in_the_tracker_frame() -> None:
    config = SweepConfig(sigma_positions=(1e-6,), poses=(9,), validation_poses=2, **REAL)
    scene = make_scene(config, 0, 0)
    assert scene.frames is not None and np.any(scene.true.leg_scales != 1.0)
    R = quat_to_matrix(scene.quaternions)
    assert (
        np.max(np.abs(scene.encoders - true_displacements(scene.true, scene.positions, R))) <= 1e-12
    )
    p_tm, R_tm = platform_in_tracker(scene.frames, scene.positions, R)
    assert np.max(np.abs(scene.measured_positions - p_tm)) <= 1e-12
    q = matrix_to_quat(R_tm)
    sign = np.sign(np.sum(q * scene.measured_quaternions, axis=1))[:, None]
    assert np.max(np.abs(scene.measured_quaternions - sign * q)) <= 1e-12
    # The analytic scene of the same seeds: the same hidden truth, frames included.
    analytic = make_scene(dataclasses.replace(config, simulator="analytic"), 0, 0)
    assert analytic.true.allclose(scene.true)
    assert analytic.frames is not None
    assert np.array_equal(
        analytic.frames.base_in_tracker.position, scene.frames.base_in_tracker.position
    )
