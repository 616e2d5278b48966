"""Honest uncertainty: the bound is attained with frames, the adequacy test fires when it
should and only then, assumed noise is rescaled, and `--noise estimate` finds the noise."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.gauge import frames_in_gauge, poses_in_gauge, to_gauge
from calib.estimation.gls import identify_gls
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.procedure import identify_measurements, resolve_noise
from calib.mechanism.design import Design, default_design
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.fisher import cramer_rao_bound
from calib.statistics.noise_estimate import estimate_noise
from calib.warning_records import WarningCode
from tests.tracker_data import campaign, perturbed, poses, random_frames

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)
TRIALS = 200


@pytest.mark.slow
def test_gls_with_frames_attains_the_gauge_fixed_bound_and_the_test_rarely_fires() -> None:
    rng = np.random.default_rng(77)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    p, R = poses(nominal, 40, rng)
    truth_g, G, H = to_gauge(truth, nominal)
    bound = cramer_rao_bound(
        truth_g, *poses_in_gauge(p, R, G, H), NOISE, 48, frames_in_gauge(frames, G, H), nominal
    )
    # 48 parameters less the 12 gauge directions: the bound has rank 36.
    values = np.linalg.eigvalsh(bound)
    assert int(np.sum(values > 1e-10 * values[-1])) == 36
    pinv = np.linalg.pinv(bound, rcond=1e-10, hermitian=True)
    maha, z2, alarms = [], [], 0
    for _ in range(TRIALS):
        result = identify_gls(
            nominal, campaign(truth, frames, p, R, NOISE, rng), 48, NOISE, frame="tracker"
        )
        e = result.theta - truth_g.to_theta(48)
        maha.append(float(e @ pinv @ e))
        z2.append(np.mean((e / result.parameter_std) ** 2))
        assert result.adequacy is not None
        alarms += not result.adequacy.passed
    # Efficient estimator: e^T B^+ e ~ chi-square(36), mean 36, sd of the mean of 200
    # sqrt(72 / 200) = 0.6; 4 sd = 2.4.
    assert abs(np.mean(maha) - 36.0) <= 2.4
    # z^2 averaged over 48 correlated parameters: its per-trial variance is at most 2 (all
    # parameters perfectly correlated), so the mean of 200 has sd <= 0.1; 4 sd = 0.4.
    assert abs(np.mean(z2) - 1.0) <= 0.4
    # The reported std is the bound's, to first order in the noise.
    np.testing.assert_allclose(result.parameter_std, np.sqrt(np.diag(bound)), rtol=0.05)
    # False alarms at alpha 1e-3: Poisson(0.2) over 200 clean data sets; P(>= 4) = 6e-5.
    assert alarms <= 3


def _base_campaign(seed: int, noise: PoseNoise, n: int = 60) -> tuple[Measurements, Design]:
    """Base-frame measurements without metadata: as a user's file, noise not recorded."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    m = campaign(truth, Frames.identity(), *poses(nominal, n, rng), noise, rng)
    return Measurements(m.positions, m.quaternions, m.encoders), truth


def test_adequacy_fires_at_ten_times_the_noise_and_on_one_outlier() -> None:
    nominal = default_design()
    m, _ = _base_campaign(5, NOISE.scaled(10.0))
    result = identify_gls(nominal, m, 36, NOISE)
    assert result.adequacy is not None and not result.adequacy.passed
    # The whitened residuals are 10x on every pose: the factor is 10 up to the fit.
    assert 9.0 <= result.adequacy.residual_factor <= 11.0
    m, _ = _base_campaign(6, NOISE)
    pos = m.positions.copy()
    pos[17] += np.array([1e-3, 0.0, 0.0])  # one 1 mm blunder: 100 sigma
    planted = Measurements(pos, m.quaternions, m.encoders)
    noise = resolve_noise(
        planted, "m", NOISE.sigma_position, NOISE.sigma_rotation, NOISE.sigma_encoder
    )
    result = identify_measurements(nominal, planted, 36, "gls", noise, "m.csv")
    assert result.adequacy is not None and not result.adequacy.passed
    assert len(result.warnings) == 2
    codes = [w.code for w in result.warnings]
    assert codes == [WarningCode.INADEQUATE, WarningCode.POSE_STANDS_OUT]
    assert "larger than the noise model" in result.warnings[0].message
    assert "--method gls-robust" in result.warnings[0].message
    # The blunder's row is named by its file line (data row 17 is line 19).
    assert result.warnings[1].message.startswith("the largest pose residual is at line 19,")
    robust = identify_measurements(nominal, planted, 36, "gls-robust", noise, "m.csv")
    assert robust.outliers == (17,)
    assert robust.warnings == ()


def test_assumed_noise_rescales_the_std_by_the_variance_factor() -> None:
    # Real noise 5x the assumed one in every component: the a-posteriori variance factor
    # is then ~25, and the rescaled std are those weighting by the real noise would give.
    nominal = default_design()
    real = ASSUMED_NOISE.scaled(5.0)
    z2 = []
    for seed in range(40):
        m, truth = _base_campaign(200 + seed, real)
        choice = resolve_noise(m, "m.csv")
        assert choice.assumed
        result = identify_measurements(nominal, m, 36, "gls", choice, "m.csv")
        assert any("a-posteriori variance factor" in n for n in result.notes)
        assert result.adequacy is not None
        # chi-square on 324 dof: the variance factor has relative sd sqrt(2/324) = 8 %,
        # its root 4 %: 4 sd around 5 is 4.2..5.8.
        assert 4.2 <= result.adequacy.residual_factor <= 5.8
        assert result.warnings[0].message.startswith(
            f"the residuals are {result.adequacy.residual_factor:.3g}x larger"
        )
        e = result.theta - truth.to_theta(36)
        z2.append(np.mean((e / result.parameter_std) ** 2))
    # As in the bound test: mean of 40 per-trial means with variance <= 2: 4 sd = 0.9;
    # unscaled the mean would be ~25.
    assert abs(np.mean(z2) - 1.0) <= 0.9


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_noise_estimate_recovers_the_sigmas(frame: str) -> None:
    rng = np.random.default_rng(90)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng) if frame == "tracker" else Frames.identity()
    real = PoseNoise(50e-6, 200e-6, 20e-6)  # motion capture and motor encoders
    m = campaign(truth, frames, *poses(nominal, 100, rng), real, rng)
    found = estimate_noise(nominal, m, 48, frame)
    c = found.components
    assert np.all(c.estimable)
    truth_sigma = np.array([real.sigma_position, real.sigma_rotation, real.sigma_encoder])
    # REML estimates are asymptotically normal with the reported standard errors: 4 of
    # them (a 6e-5 two-sided chance per component).
    assert np.all(np.abs(c.sigma - truth_sigma) <= 4 * c.std_error)
    assert "noise estimated from the residuals" in found.describe()
