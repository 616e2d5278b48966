"""The model-adequacy test (calib.statistics.adequacy): false-alarm rate, power, and the p-value."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.special import bdtr, bdtrc

from calib.errors import CalibError
from calib.statistics.adequacy import ALPHA, adequacy_test

Array = NDArray[np.float64]


def projected_noise(trials: int, n: int, p: int, rng: np.random.Generator) -> Array:
    """(trials, n, 6) white noise projected off a random (6n, p) Jacobian's column space.

    That is what whitened GLS residuals are to first order: chi-square with 6n - p dof.
    """
    Qj, _ = np.linalg.qr(rng.normal(size=(6 * n, p)))
    e = rng.normal(size=(trials, 6 * n))
    w: Array = e - (e @ Qj) @ Qj.T
    return w.reshape(trials, n, 6)


def binomial_band(trials: int, rate: float, tail: float = 1e-6) -> tuple[int, int]:
    """[lo, hi] holding a Binomial(trials, rate) count except with probability <= 2 * tail."""
    ks = np.arange(trials + 1)
    lo = int(ks[bdtr(ks - 1, trials, rate) <= tail].max(initial=0)) if rate > 0 else 0
    hi = int(ks[bdtrc(ks, trials, rate) <= tail].min())
    return lo, hi


def test_false_alarm_rate_is_alpha() -> None:
    rng = np.random.default_rng(20240601)
    trials, n, p = 20000, 20, 24
    w = projected_noise(trials, n, p, rng)
    fails = sum(not adequacy_test(w[t], p).passed for t in range(trials))
    # The count of false alarms is Binomial(20000, 1e-3), mean 20; the band holds it except
    # with probability 2e-6, so a correct test fails here essentially never.
    lo, hi = binomial_band(trials, ALPHA)
    assert lo <= fails <= hi, (lo, fails, hi)
    # Power of this check: counting the 24 parameters as residual dof (dof 120 instead of
    # 96) shifts the threshold by ~24 / sqrt(2 * 96) ~ 1.7 null standard deviations, and
    # the count drops below the band. So the band does detect a wrong dof.
    wrong = sum(not adequacy_test(w[t], 0).passed for t in range(trials))
    assert wrong < lo


def test_fires_when_residuals_are_ten_times_the_noise() -> None:
    rng = np.random.default_rng(7)
    n, p = 50, 36
    w = 10.0 * projected_noise(1, n, p, rng)[0]
    result = adequacy_test(w, p)
    assert not result.passed
    assert result.dof == 6 * n - p
    # chi2 / dof estimates 100 with relative std sqrt(2 / 264) = 8.7 %, so its square root
    # is 10 within 4 * 4.4 % (4 sigma) = 1.74 -> 10 +- 1.8.
    assert abs(result.residual_factor - 10.0) < 1.8
    warning = result.warning()
    assert warning is not None
    assert "\n" not in warning
    assert f"{result.residual_factor:.3g}x larger" in warning
    for hint in ("--method gls-robust", "--model 48", "--frame tracker", "--noise estimate"):
        assert hint in warning
    assert "FAILED" in result.describe()


def test_clean_residuals_pass_without_warning() -> None:
    rng = np.random.default_rng(8)
    w = projected_noise(1, 50, 36, rng)[0]
    result = adequacy_test(w, 36)
    assert result.passed
    assert result.warning() is None
    assert "passed" in result.describe()
    record = result.to_dict()
    json.dumps(record, allow_nan=False)
    assert record["dof"] == 264
    assert record["passed"] is True


def upper_tail_even_dof(chi2: float, dof: int) -> float:
    """P(chi-square(dof) > chi2) for even dof, in closed form (a Poisson sum).

    For dof = 2k the survival function is exp(-x/2) sum_{i<k} (x/2)^i / i!; summed in
    log space so that exp(-406) does not underflow before it multiplies the sum.
    """
    half = chi2 / 2.0
    logs = [i * math.log(half) - math.lgamma(i + 1) - half for i in range(dof // 2)]
    top = max(logs)
    return math.exp(top) * math.fsum(math.exp(v - top) for v in logs)


@pytest.mark.parametrize(("chi2", "n", "p"), [(812.0, 55, 36), (300.0, 55, 36), (30.0, 10, 6)])
def test_p_value_matches_the_closed_form(chi2: float, n: int, p: int) -> None:
    w = np.full((n, 6), math.sqrt(chi2 / (6 * n)))
    result = adequacy_test(w, p)
    assert result.dof == 6 * n - p
    assert result.chi2 == pytest.approx(chi2, rel=1e-14)
    assert result.variance_factor == pytest.approx(chi2 / result.dof, rel=1e-14)
    # Both sides are accurate to a few hundred ulps (chdtrc's incomplete gamma; the sum's
    # <= dof / 2 rounded terms): 1e-10 relative is far above either's round-off.
    assert result.p_value == pytest.approx(upper_tail_even_dof(chi2, result.dof), rel=1e-10)
    assert result.passed == (result.p_value >= ALPHA)


def test_describe_reads_like_the_summary_line() -> None:
    w = np.full((55, 6), math.sqrt(812.0 / 330))
    text = adequacy_test(w, 36).describe()
    # P(chi-square(294) > 812) = 4.4e-50 (the closed form above gives the same).
    assert text.startswith(
        "model adequacy: chi-square 812 on 294 dof, p = 4.4e-50: residuals 1.66x the noise model"
    )


def test_stacked_residuals_are_accepted() -> None:
    rng = np.random.default_rng(3)
    w = rng.normal(size=(40, 6))
    assert adequacy_test(w.reshape(-1), 10) == adequacy_test(w, 10)


def test_no_degrees_of_freedom_is_an_error() -> None:
    with pytest.raises(CalibError, match="no degrees of freedom"):
        adequacy_test(np.zeros((5, 6)), 36)
    with pytest.raises(CalibError, match="no degrees of freedom"):
        adequacy_test(np.zeros((6, 6)), 36)  # exactly 36 residuals for 36 parameters
    with pytest.raises(CalibError, match=r"\(n, 6\)"):
        adequacy_test(np.zeros((10, 5)), 3)
    with pytest.raises(CalibError, match="finite"):
        adequacy_test(np.array([1.0, np.nan, 0.0]), 1)
