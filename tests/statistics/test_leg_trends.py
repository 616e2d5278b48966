"""Per-leg residual trends (calib.statistics.leg_trends): planted scale errors are found, clean data
is quiet."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.special import bdtr, bdtrc

from calib.errors import CalibError
from calib.statistics.leg_trends import (
    critical_t,
    leg_trends,
    significant_offsets,
    significant_trends,
)

Array = NDArray[np.float64]


def binomial_band(trials: int, rate: float, tail: float = 1e-6) -> tuple[int, int]:
    """[lo, hi] holding a Binomial(trials, rate) count except with probability <= 2 * tail."""
    ks = np.arange(trials + 1)
    lo = int(ks[bdtr(ks - 1, trials, rate) <= tail].max(initial=0))
    hi = int(ks[bdtrc(ks, trials, rate) <= tail].min())
    return lo, hi


def heteroscedastic(n: int, rng: np.random.Generator) -> tuple[Array, Array, Array]:
    """q (n, 6) uniform in 0..0.2 m, variances (n, 6) growing 100-fold with q, noise (n, 6).

    Variances that change along q make an unweighted fit's standard errors wrong, so the
    calibration tests below see whether the weights are used.
    """
    q = rng.uniform(0.0, 0.2, (n, 6))
    variance = (1e-6 * (0.1 + 5.0 * q)) ** 2
    return q, variance, rng.normal(size=(n, 6)) * np.sqrt(variance)


def test_a_planted_scale_error_names_its_leg() -> None:
    rng = np.random.default_rng(31)
    n = 60
    q = rng.uniform(0.0, 0.2, (n, 6))
    variance = np.full((n, 6), 1e-6**2)
    r = rng.normal(0.0, 1e-6, (n, 6))
    r[:, 2] += 1e-3 * q[:, 2]  # leg 3's scale is 1e-3 off: 200 um at full stroke
    r[:, 4] += 2e-5  # leg 5's L0 is 20 um off
    trends = leg_trends(r, q, variance)
    assert [tr.leg for tr in trends] == [1, 2, 3, 4, 5, 6]
    assert [tr.leg for tr in significant_trends(trends, n)] == [3]
    assert [tr.leg for tr in significant_offsets(trends, n)] == [5]
    leg3 = trends[2]
    # slope_std ~ 1 um / (0.058 m * sqrt(60)) ~ 2.2e-6: the slope within 4 of them.
    assert abs(leg3.slope - 1e-3) <= 4 * leg3.slope_std
    assert leg3.slope_std == pytest.approx(1e-6 / (np.std(q[:, 2]) * np.sqrt(n)), rel=0.25)
    assert abs(trends[4].offset - 2e-5) <= 4 * abs(trends[4].offset / trends[4].offset_t)


def test_fit_matches_weighted_least_squares() -> None:
    rng = np.random.default_rng(32)
    n = 40
    q, variance, e = heteroscedastic(n, rng)
    r = e + 3e-4 * q + 1e-5
    trends = leg_trends(r, q, variance)
    for i, tr in enumerate(trends):
        sw = 1.0 / np.sqrt(variance[:, i])
        X = np.stack([np.ones(n), q[:, i]], axis=1)
        coef, chi2, _, _ = np.linalg.lstsq(X * sw[:, None], r[:, i] * sw, rcond=None)
        cov = np.linalg.inv((X * sw[:, None]).T @ (X * sw[:, None])) * chi2[0] / (n - 2)
        std = np.sqrt(np.diag(cov))
        # Two well-conditioned (cond ~ 30) 2-parameter solves: both accurate to ~1e-14
        # relative; 1e-9 is far above their round-off.
        assert tr.offset == pytest.approx(coef[0], rel=1e-9)
        assert tr.slope == pytest.approx(coef[1], rel=1e-9)
        assert tr.slope_std == pytest.approx(std[1], rel=1e-9)
        assert tr.t == pytest.approx(coef[1] / std[1], rel=1e-9)
        assert tr.offset_t == pytest.approx(coef[0] / std[0], rel=1e-9)


def test_clean_data_gives_no_trend_beyond_the_false_alarm_rate() -> None:
    rng = np.random.default_rng(33)
    trials, n = 500, 60
    flagged = 0
    for _ in range(trials):
        q, variance, r = heteroscedastic(n, rng)
        flagged += bool(significant_trends(leg_trends(r, q, variance), n))
    # Six independent legs each tested at 1e-3 / 6: any flag with probability
    # 1 - (1 - 1e-3 / 6)^6 <= 1e-3, so the count is at most Binomial(500, 1e-3) (mean 0.5).
    _, hi = binomial_band(trials, 1e-3)
    assert flagged <= hi


def test_the_t_statistic_is_calibrated_on_few_poses() -> None:
    # At n = 8 (6 dof) the Student-t and normal quantiles differ a lot, and the variances
    # vary 100-fold: the count tells a wrong quantile, a missing Bonferroni factor or
    # unused weights from the right test. Per leg the two-sided rate is alpha / 6 = 1e-2,
    # any of six independent legs 1 - 0.99^6 = 5.85 %. (Normal quantile: 23 %; no
    # Bonferroni: 31 %.)
    rng = np.random.default_rng(34)
    trials, n, alpha = 2000, 8, 0.06
    flagged = 0
    t_values: list[float] = []
    for _ in range(trials):
        q, variance, r = heteroscedastic(n, rng)
        trends = leg_trends(r, q, variance)
        flagged += bool(significant_trends(trends, n, alpha))
        t_values.extend(tr.t for tr in trends)
    lo, hi = binomial_band(trials, 1.0 - (1.0 - alpha / 6) ** 6)
    assert lo <= flagged <= hi, (lo, flagged, hi)
    # Each leg's t is Student-t(6): |t| > t_0.975(6) = 2.447 with probability 5 % exactly.
    exceed = int(np.sum(np.abs(t_values) > critical_t(n, 0.05 * 6)))
    lo, hi = binomial_band(len(t_values), 0.05)
    assert lo <= exceed <= hi, (lo, exceed, hi)


def test_scale_comes_from_the_scatter() -> None:
    # A noise model 10x too optimistic must not turn random slopes significant.
    rng = np.random.default_rng(35)
    q, variance, r = heteroscedastic(30, rng)
    a = leg_trends(r, q, variance)
    b = leg_trends(r, q, variance / 100.0)
    for x, y in zip(a, b, strict=True):
        assert y.t == pytest.approx(x.t, rel=1e-12)
        assert y.slope_std == pytest.approx(x.slope_std, rel=1e-12)


def test_bad_inputs_raise() -> None:
    rng = np.random.default_rng(36)
    q, variance, r = heteroscedastic(10, rng)
    with pytest.raises(CalibError, match=r"\(n, 6\)"):
        leg_trends(r[:, :5], q, variance)
    with pytest.raises(CalibError, match="positive"):
        leg_trends(r, q, -variance)
    with pytest.raises(CalibError, match=">= 3"):
        leg_trends(r[:2], q[:2], variance[:2])
    flat = q.copy()
    flat[:, 3] = 0.05
    with pytest.raises(CalibError, match="leg 4's displacement does not vary"):
        leg_trends(r, flat, variance)
    with pytest.raises(CalibError, match="alpha"):
        significant_trends(leg_trends(r, q, variance), 10, alpha=1.5)
