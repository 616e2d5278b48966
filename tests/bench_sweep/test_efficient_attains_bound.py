"""The efficient estimator attains the Cramer-Rao bound in a 200-trial sweep.

"In a 200-trial sweep over position sigma from 1 um to 100 um (orientation sigma scaled
with it, 5 urad per um), 60 poses, the efficient estimator's RMSE / bound <= 1.1 at every
level, and the RMS of its z-scores lies in 0.9..1.1; the paper's method is reported
beside it." Run on the MuJoCo bench (the scene is simulated once; the trials are the
cost, about 17 s serial).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.recording import read_rows
from bench.sweep.executors import SerialExecutor
from bench.sweep.experiment import SweepConfig, log_levels, make_scene, run_sweep
from calib.mechanism.rotations import quat_to_matrix
from calib.statistics.fisher import cramer_rao_bound, ols_covariance
from tests.monte_carlo import mean_square_band

TRIALS = 200
LEVELS = log_levels(1e-6, 1e-4, 5)


@pytest.mark.slow
def test_efficient_estimator_attains_the_bound_at_every_level(tmp_path: Path) -> None:
    config = SweepConfig(
        sigma_positions=LEVELS, rotation_per_position=5.0, trials=TRIALS, poses=(60,)
    )
    assert config.simulator == "mujoco"
    outcome = run_sweep(config, tmp_path, SerialExecutor())
    assert outcome.rows is not None
    rows = {(r.sigma_position, r.estimator): r for r in outcome.rows}
    assert len(rows) == len(outcome.rows) == 2 * len(LEVELS)
    scene = make_scene(config, 0, 0)  # the same seeded scene the sweep simulated
    R = quat_to_matrix(scene.quaternions)
    for level, sigma in enumerate(LEVELS):
        gls, paper = rows[(sigma, "gls")], rows[(sigma, "paper")]
        assert gls.sigma_rotation == paper.sigma_rotation == 5.0 * sigma
        assert gls.trials == paper.trials == TRIALS
        noise = config.noise(level)
        crb = cramer_rao_bound(scene.true, scene.positions, R, noise, 36)
        ols = ols_covariance(scene.true, scene.positions, R, noise, 36)
        d = 1 / np.sqrt(np.diag(crb))
        corr = crb * d[:, None] * d[None, :]
        # The bar. The GLS errors are N(0, CRB) to first order (the nonlinearity's bias
        # is O(sigma_rot, sigma / leg length) <= 5e-4 relative), so ratio^2 is a mean of
        # |e|^2 / tr(CRB), and z_rms^2 one of |z|^2 / 36 with z ~ N(0, corr): 4 sd of
        # them are 0.17 and 0.15 on this scene, so 1.1^2 - 1 = 0.21 and 1 - 0.9^2 = 0.19
        # sit about 5 sd out: a pass is not luck and a failure is not Monte Carlo noise.
        assert gls.ratio <= 1.1
        assert 0.9 <= gls.z_rms <= 1.1
        # Tighter than the bar: within 4 sd of 1 on both sides (below 1 would mean the
        # bound or the reported covariance is wrong).
        assert abs(gls.ratio**2 - 1) < mean_square_band(crb, TRIALS)
        assert abs(gls.z_rms**2 - 1) < mean_square_band(corr, TRIALS)
        # The paper's method beside it: its errors follow the least-squares sandwich
        # covariance, whose trace is 1.7 x the bound's here, far beyond the band: it is
        # visibly not efficient.
        assert paper.ratio > gls.ratio
        assert paper.ratio**2 > 1 + mean_square_band(crb, TRIALS)
        assert paper.rmse_over_predicted is not None
        assert abs(paper.rmse_over_predicted**2 - 1) < mean_square_band(ols, TRIALS)
        for row in (gls, paper):
            assert row.converged_fraction == 1.0
            # Validation error follows the noise, far below the 1 mm hidden errors.
            assert row.val_position_rms < 100 * sigma
    series, timelines = read_rows(tmp_path / "sweep.rrd")
    assert "log10_sigma_position_mdec" in timelines
    # One point per level: each estimator's RMSE, z RMS and validation, and the bound.
    for name in ("paper", "gls"):
        for kind in ("rmse", "z_rms", "validation"):
            assert series[f"/sweep/n60/{kind}/{name}"] == len(LEVELS)
    assert series["/sweep/n60/rmse/bound"] == len(LEVELS)
