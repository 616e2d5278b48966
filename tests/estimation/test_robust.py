"""Robust GLS (calib.estimation.robust): outlier poses are rejected, reported by row, and
harmless."""

from __future__ import annotations

import re

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.gls import identify_gls
from calib.estimation.robust import RobustOptions, identify_robust
from calib.mechanism.design import Design, Model, default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rpy_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode

Array = NDArray[np.float64]
NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def noisy(seed: int, n: int = 60) -> tuple[Design, Design, Measurements]:
    rng = np.random.default_rng(seed)
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.04, 0.04, (n, 3))
    R = rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))
    return nominal, true, sample_measurements(p, R, inverse_kinematics(true, p, R), NOISE, rng)


def test_clean_data_gives_the_gls_estimate() -> None:
    nominal, _, m = noisy(1)
    robust = identify_robust(nominal, m, 36, NOISE)
    gls = identify_gls(nominal, m, 36, NOISE)
    assert robust.outliers == ()
    assert robust.method == "gls-robust"
    # Same minimum of the same cost, reached from another start: round-off apart.
    assert np.allclose(robust.theta, gls.theta, rtol=0, atol=1e-12)
    assert np.allclose(robust.covariance, gls.covariance, rtol=1e-6)


def test_outlier_poses_are_reported_by_row_and_do_not_bias() -> None:
    nominal, true, m = noisy(2)
    rows = [7, 30, 51]
    pos = m.positions.copy()
    # 20 to 50 sigma blunders: a mis-read tracker target.
    pos[rows] += np.array([[5e-4, 0, 0], [0, -3e-4, 2e-4], [0, 0, 2e-4]])
    bad = Measurements(pos, m.quaternions, m.encoders)
    robust = identify_robust(nominal, bad, 36, NOISE)
    assert robust.outliers == tuple(rows)
    # Rows are named by their line in the CSV (the header is line 1).
    assert any("(their file lines): 9, 32, 53" in n for n in robust.notes)
    assert robust.to_dict()["outlier_rows"] == [8, 31, 52]
    # The JSON names them by the same file lines as the notes and the command line.
    assert robust.to_dict()["outlier_lines"] == [9, 32, 53]
    clean = identify_gls(nominal, m.subset(np.setdiff1d(np.arange(60), rows)), 36, NOISE)
    # Rejection leaves exactly the clean-row problem: the same estimate.
    assert np.allclose(robust.theta, clean.theta, rtol=0, atol=1e-12)
    naive = identify_gls(nominal, bad, 36, NOISE)
    truth = true.to_theta(36)
    err_naive = np.sqrt(np.mean((naive.theta - truth) ** 2))
    err_robust = np.sqrt(np.mean((robust.theta - truth) ** 2))
    assert err_robust < 0.5 * err_naive
    assert err_robust < 3 * np.sqrt(np.mean(robust.parameter_std**2))


def test_noise_assumed_far_too_small_is_a_warning_not_a_purge() -> None:
    nominal, _, m = noisy(3)
    result = identify_robust(nominal, m, 36, NOISE.scaled(0.1))
    # Residuals 10x the stated noise on every pose: nothing stands out, nothing goes.
    assert result.outliers == ()
    assert len(result.warnings) == 1
    assert result.warnings[0].code is WarningCode.MODEL_ERROR
    assert "model error suspected, no pose rejected" in result.warnings[0].message
    # The median pose's residual over the noise: 10 up to the median's scatter (~0.8 /
    # sqrt(60) of d^2, i.e. ~5 % of the factor; 4 of those is +-20 %).
    factor = float(re.search(r"residuals are (\S+)x the noise", result.warnings[0].message)[1])  # type: ignore[index]
    assert 8.0 <= factor <= 12.0


def test_clean_data_loses_no_pose_over_many_draws() -> None:
    # False-alarm probability per data set is RobustOptions().false_alarm = 1 %
    # (Bonferroni), plus the trend tests' 1e-3: in 40 clean data sets, P(>= 3 with a
    # rejection or a model-error warning) is below 1e-2 for a rate of 1.1 %.
    hits = 0
    for seed in range(100, 140):
        nominal, _, m = noisy(seed, 40)
        r = identify_robust(nominal, m, 36, NOISE)
        hits += bool(r.outliers or r.warnings)
    assert hits <= 2


def test_a_pure_scale_error_is_named_not_rejected() -> None:
    rng = np.random.default_rng(11)
    nominal = default_design()
    scales = np.ones(6)
    scales[3] = 1.0 + 2e-3  # leg 4's encoder 0.2 % off: 0.2 mm over the stroke
    true = nominal.with_theta(
        np.concatenate([nominal.to_theta(42) + np.r_[rng.normal(0, 1e-3, 36), np.zeros(6)], scales])
    )
    n = 60
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.04, 0.04, (n, 3))
    R = rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))
    m = sample_measurements(p, R, inverse_kinematics(true, p, R), NOISE, rng)
    models: tuple[Model, ...] = (36, 42)
    for model in models:
        result = identify_robust(nominal, m, model, NOISE)
        assert result.outliers == (), model
        assert len(result.warnings) == 1, model
        assert result.warnings[0].code is WarningCode.MODEL_ERROR, model
        warning = result.warnings[0].message
        assert "model error suspected" in warning
        assert "leg 4" in warning and "scale s_4" in warning and "--model 48" in warning
    # With the scale in the model the data fit: no warning, no rejection.
    fitted = identify_robust(nominal, m, 48, NOISE)
    assert fitted.outliers == () and fitted.warnings == ()
    assert abs(fitted.design.leg_scales[3] - scales[3]) < 4 * fitted.parameter_std[45]


def test_robust_options_are_validated() -> None:
    with pytest.raises(CalibError, match="false_alarm"):
        RobustOptions(false_alarm=0.0)
    with pytest.raises(CalibError, match="reweight_rounds"):
        RobustOptions(reweight_rounds=0)
