"""The efficient estimator (calib.estimation.gls): exactness, efficiency and honest covariance."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError
from calib.estimation.gls import identify_gls, whitened_problem
from calib.estimation.paper import SolverOptions, identify_paper
from calib.mechanism.design import Design, Model, default_design
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rpy_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import Measurements
from calib.statistics.fisher import cramer_rao_bound, ols_covariance, residual_covariance, whitening

Array = NDArray[np.float64]


def poses(n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n random poses within +-40 mm and +-0.1 rad of home."""
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.04, 0.04, (n, 3))
    return p, rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))


def problem(model: Model, n: int, seed: int) -> tuple[Design, Design, Array, Array, Array]:
    """Nominal, hidden truth (1 mm errors on the model's parameters), true poses and q."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    true = nominal.with_theta(nominal.to_theta(model) + rng.normal(0.0, 1e-3, model))
    p, R = poses(n, rng)
    return nominal, true, p, R, inverse_kinematics(true, p, R)


@pytest.mark.parametrize("model", [36, 42, 48])
def test_noise_free_data_gives_back_the_truth(model: Model) -> None:
    nominal, true, p, R, q = problem(model, 30, 1)
    m = Measurements(p, matrix_to_quat(R), q)
    result = identify_gls(nominal, m, model, PoseNoise(1e-6, 5e-6, 1e-7))
    assert result.status == "converged"
    assert result.method == "gls"
    # Round-off floor, as for the paper's method (tests/estimation/test_paper_method.py): each
    # residual carries round-off of std <= eps * 1 m (a few half-ulps of the 0.6-0.8 m leg
    # lengths),
    # and the solution maps a residual perturbation dr to G dr, G = (L^-1 J)^+ L^-1, so
    # each parameter's round-off has std <= |G|_2 eps * 1 m. The gain is computed here
    # (about 130 for 36, 520 for 42 parameters): 1e-12 m is then >= 8 of those std (the
    # measured error is ~3e-14 m). The stopping rule adds nothing comparable: the last
    # step is <= xtol = 1e-13 m and Gauss-Newton leaves only a second-order error behind
    # it. (DESIGN.md's 1e-9 m is the bar for MuJoCo bench data; this is analytic data.)
    # Stopped at xtol, or where the step stopped shrinking below 1e3 xtol (round-off).
    assert result.trace[-1].step_norm <= 1e3 * SolverOptions().xtol
    gain = round_off_gain(true, m, model, PoseNoise(1e-6, 5e-6, 1e-7))
    assert 8 * gain * np.finfo(float).eps * 1.0 <= 1e-12
    assert np.max(np.abs(result.theta - true.to_theta(model))) <= 1e-12
    costs = [r.cost for r in result.trace]
    assert costs[-1] < 1e-6 * costs[0]
    assert any("weighted by" in note for note in result.notes)


def round_off_gain(design: Design, m: Measurements, model: Model, noise: PoseNoise) -> float:
    """|G|_2 of the GLS map from residuals (6n,) [m] to parameters (model,) [m] at `design`."""
    _, _, W = whitened_problem(design, m, noise, model)
    Linv = np.linalg.inv(whitening(residual_covariance(design, m.positions, m.rotations, noise)))
    n = len(m)
    blocks = np.zeros((n, 6, n, 6))
    blocks[np.arange(n), :, np.arange(n), :] = Linv
    G = np.linalg.pinv(W.reshape(-1, model)) @ blocks.reshape(6 * n, 6 * n)
    return float(np.linalg.norm(G, 2))


def standardised_mse_tolerance(cov: Array, trials: int) -> float:
    """4 sigma of the relative error of a Monte Carlo mean of |e|^2 for e ~ N(0, cov).

    |e|^2 has mean tr(cov) and variance 2 tr(cov^2), so the mean of `trials` draws has
    relative std sqrt(2 tr(cov^2) / trials) / tr(cov). The nonlinearity's bias at these
    noise levels is O(sigma / leg length) ~ 1e-4 relative, negligible beside it.
    """
    return float(4 * np.sqrt(2 * np.trace(cov @ cov) / trials) / np.trace(cov))


@pytest.mark.parametrize(("model", "trials"), [(36, 120), (42, 80)])
def test_gls_attains_the_bound_and_the_paper_method_does_not(model: Model, trials: int) -> None:
    nominal, true, p, R, q = problem(model, 40, 2)
    noise = PoseNoise(2e-5, 1e-4, 1e-6)
    crb = cramer_rao_bound(true, p, R, noise, model)
    ols = ols_covariance(true, p, R, noise, model)
    rng = np.random.default_rng(3)
    err_gls, err_paper, z2 = [], [], []
    for _ in range(trials):
        m = sample_measurements(p, R, q, noise, rng)
        gls = identify_gls(nominal, m, model, noise)
        paper = identify_paper(nominal, m, model)
        e = gls.theta - true.to_theta(model)
        err_gls.append(e @ e)
        err_paper.append(float(np.sum((paper.theta - true.to_theta(model)) ** 2)))
        z2.append(float(np.sum((e / gls.parameter_std) ** 2)))
    assert abs(np.mean(err_gls) / np.trace(crb) - 1) < standardised_mse_tolerance(crb, trials)
    # The paper's per-chain least squares follows its own (sandwich) covariance, not the bound.
    assert abs(np.mean(err_paper) / np.trace(ols) - 1) < standardised_mse_tolerance(ols, trials)
    assert np.mean(err_paper) > np.mean(err_gls)
    # z-scores use the reported covariance; their sum of squares over parameters has mean
    # `model` and variance 2 tr(rho^2), rho the bound's correlation matrix.
    d = np.sqrt(np.diag(crb))
    rho = crb / np.outer(d, d)
    tol = 4 * np.sqrt(2 * np.trace(rho @ rho) / trials) / model
    assert abs(np.mean(z2) / model - 1) < tol


def test_translation_only_data_names_the_lost_directions() -> None:
    nominal, true, p, _, _ = problem(36, 30, 4)
    R = np.broadcast_to(np.eye(3), (30, 3, 3))
    m = Measurements(p, matrix_to_quat(R), inverse_kinematics(true, p, R))
    with pytest.raises(IdentifiabilityError, match="unidentifiable parameter direction"):
        identify_gls(nominal, m, 36, PoseNoise(1e-6, 5e-6))


def test_missing_or_degenerate_noise_is_refused() -> None:
    nominal, _, p, R, q = problem(36, 30, 5)
    m = Measurements(p, matrix_to_quat(R), q)
    with pytest.raises(CalibError, match="needs the tracker"):
        identify_gls(nominal, m, 36, None)
    with pytest.raises(CalibError, match="cannot weight"):
        identify_gls(nominal, m, 36, PoseNoise(0.0, 1e-6))
