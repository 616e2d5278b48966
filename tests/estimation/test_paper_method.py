"""The paper's per-chain iterative least squares: exact recovery, statistics, and refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import IdentifiabilityError
from calib.estimation.paper import SolverOptions, identify_paper
from calib.mechanism.design import Design, Model, chain_indices, default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics, residual_jacobian
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.fisher import ols_covariance, residual_covariance
from tests.base_data import perturbed, poses, radius
from tests.designs import DESIGNS

Array = np.ndarray


def measure(truth: Design, p: Array, R: Array) -> Measurements:
    return Measurements(p, matrix_to_quat(R), inverse_kinematics(truth, p, R))


@pytest.mark.parametrize("model", [36, 42, 48])
@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_noise_free_data_gives_the_parameters_back(name: str, model: Model) -> None:
    nominal = DESIGNS[name]
    rng = np.random.default_rng(20 + model)
    truth = perturbed(nominal, model, rng)
    m = measure(truth, *poses(nominal, 60, rng))
    result = identify_paper(nominal, m, model)
    assert result.status == "converged"
    # Round-off floor: leg lengths carry ~1e-16 relative error, amplified by the chain
    # condition number (< 1e4 here) over ~1 m: 1e-12 m holds with a margin.
    assert np.abs(result.theta - truth.to_theta(model)).max() <= 1e-12
    assert result.residual_rms <= 1e-14 * max(1.0, float(np.mean(nominal.leg_offsets)))
    assert result.iterations == len(result.trace) <= 10
    assert result.trace[0].residual_rms > 1e-6 * radius(nominal)
    # Stopped at xtol, or where the step stopped shrinking below 1e3 xtol (round-off).
    assert result.trace[-1].step_norm <= 1e3 * SolverOptions().xtol
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.trace[0].step_norm = 0.0  # type: ignore[misc]


def test_statistics_match_the_dense_problem() -> None:
    nominal = default_design()
    rng = np.random.default_rng(30)
    truth = perturbed(nominal, 42, rng)
    p, R = poses(nominal, 80, rng)
    m = measure(truth, p + rng.normal(0, 1e-5, p.shape), R)
    result = identify_paper(nominal, m, 42)
    # The same quantities from the dense (480, 42) Jacobian at the solution.
    J = residual_jacobian(result.design, m.positions, m.rotations, 42).reshape(-1, 42)
    np.testing.assert_allclose(result.condition_number, np.linalg.cond(J), rtol=1e-9)
    r = result.residuals
    var = np.sum(r**2, axis=0) / (len(m) - 7)
    cov = np.linalg.inv(J.T @ J)
    for i in range(6):
        idx = [*range(6 * i, 6 * i + 6), 36 + i]
        np.testing.assert_allclose(
            result.parameter_std[idx], np.sqrt(var[i] * np.diag(cov)[idx]), rtol=1e-8
        )
    np.testing.assert_allclose(result.covariance, result.covariance.T, rtol=0, atol=0)


def expected_z_square(truth: Design, p: Array, R: Array, noise: PoseNoise) -> tuple[Array, Array]:
    """E[z_k^2] (36,) for z_k = e_k / reported std_k, and the correlation (36, 36) of e.

    The reported std of parameter k in chain i is s_i sqrt(G_kk), G = (J_i^T J_i)^-1 and
    s_i^2 = |r_i|^2 / nu, nu = n - 6. Leg i's residual noise (n,) is Gaussian, independent
    over poses with variances D_j = C_j,ii (calib.statistics.fisher), so to first order
    E[s_i^2] = sum_j M_jj D_j / nu (M = I - J_i G J_i^T) and e_k has the true variance V_kk
    of the sandwich covariance (calib.statistics.fisher.ols_covariance, cross-leg terms included).
    If D were constant, s_i would be independent of e and z_k Student-t with nu degrees
    of freedom, E z^2 = nu / (nu - 2); D varies little over these poses, so
    E[z_k^2] = nu / (nu - 2) * V_kk / (E[s_i^2] G_kk), the last factor within 0.3 % of 1
    (a quadrature of E[e_k^2 / s_i^2] agrees to 5e-4).
    """
    V = ols_covariance(truth, p, R, noise, 36)
    C = residual_covariance(truth, p, R, noise)
    J = residual_jacobian(truth, p, R, 36)
    nu = len(p) - 6
    ez2 = np.empty(36)
    for i in range(6):
        idx = chain_indices(i, 36)
        Ji = J[:, i, idx]
        G = np.linalg.inv(Ji.T @ Ji)
        leverage = np.einsum("jk,kl,jl->j", Ji, G, Ji)  # H_jj, so M_jj = 1 - H_jj
        s2 = float(np.sum((1 - leverage) * C[:, i, i])) / nu
        ez2[idx] = nu / (nu - 2) * np.diag(V)[idx] / (s2 * np.diag(G))
    d = np.sqrt(np.diag(V))
    return ez2, V / np.outer(d, d)


def test_noisy_parameter_errors_agree_with_reported_std() -> None:
    """Monte Carlo: z = (theta_hat - theta) / reported std follows its stated law."""
    nominal = default_design()
    rng = np.random.default_rng(40)
    truth = perturbed(nominal, 36, rng)
    n = 100
    p, R = poses(nominal, n, rng)
    q = inverse_kinematics(truth, p, R)
    # Tracker-like noise on the measured pose: 10 um and 20 urad per axis.
    noise = PoseNoise(10e-6, 20e-6)
    trials = 300
    z = np.empty((trials, 36))
    for t in range(trials):
        p_meas = p + rng.normal(0.0, noise.sigma_position, p.shape)
        R_meas = rotvec_to_matrix(rng.normal(0.0, noise.sigma_rotation, p.shape)) @ R
        result = identify_paper(nominal, Measurements(p_meas, matrix_to_quat(R_meas), q), 36)
        z[t] = (result.theta - truth.to_theta(36)) / result.parameter_std
    ez2, rho = expected_z_square(truth, p, R, noise)
    # For Gaussian z with correlation rho, mean(z^2) over a trial has variance
    # 2 tr(rho^2) / 36^2. With the reported std, z_k = e_k / s_i (s_i^2 ~ chi2_nu / nu,
    # shared within a chain) and Cov(z_k^2, z_l^2) = 2 rho_kl^2 E[s^-4] + (E[s^-4] -
    # E[s^-2]^2); E[s^-4] = a = nu^2 / ((nu - 2)(nu - 4)) = 1.045, the second term
    # 1e-3 (negligible); across chains the factor E[s_i^-2 s_j^-2] is at most a. So the
    # trial mean has sd <= sqrt(2 a tr(rho^2) / trials) / 36 = 0.035 (tr(rho^2) = 226:
    # the z-scores are far from independent, 36, but far from fully correlated, 1296).
    # 4 sd around E[mean z^2] = 1.021 (not 1): a std misstated by 8 % fails.
    nu = n - 6
    a = nu**2 / ((nu - 2) * (nu - 4))
    sd = np.sqrt(2 * a * np.trace(rho @ rho) / trials) / 36
    assert abs(np.mean(z**2) - np.mean(ez2)) <= 4 * sd
    # Bias: each parameter's mean z has sd sqrt(E z_k^2 / trials); 4.5 sd over 36.
    assert np.all(np.abs(z.mean(axis=0)) <= 4.5 * np.sqrt(ez2 / trials))


def test_translation_only_poses_name_the_lost_directions() -> None:
    nominal = default_design()
    rng = np.random.default_rng(50)
    p0, _ = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (40, 3))
    m = measure(perturbed(nominal, 36, rng), p, np.broadcast_to(np.eye(3), (40, 3, 3)))
    with pytest.raises(
        IdentifiabilityError, match=r"leg 1: 3 unidentifiable .*(a1x \+ b1x|b1x \+ a1x)"
    ):
        identify_paper(nominal, m, 36)


def test_too_few_poses_are_refused() -> None:
    nominal = default_design()
    rng = np.random.default_rng(51)
    m = measure(nominal, *poses(nominal, 6, rng))
    identify_paper(nominal, m, 36)  # exactly 6 distinct poses: determined
    with pytest.raises(IdentifiabilityError, match=r"6 distinct pose.*7 parameters per chain"):
        identify_paper(nominal, m, 42)
    with pytest.raises(IdentifiabilityError, match="5 distinct pose"):
        identify_paper(nominal, m.subset(np.arange(5)), 36)


def test_duplicated_poses_are_refused() -> None:
    nominal = default_design()
    m = measure(nominal, *poses(nominal, 4, np.random.default_rng(52)))
    doubled = m.subset(np.tile(np.arange(4), 5))
    with pytest.raises(IdentifiabilityError, match=r"4 distinct pose\(s\) \(20 rows\)"):
        identify_paper(nominal, doubled, 36)


def test_translation_only_in_42_loses_a_plus_b_but_not_the_offset() -> None:
    nominal = default_design()
    rng = np.random.default_rng(53)
    p0, _ = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (40, 3))
    m = measure(nominal, p, np.broadcast_to(np.eye(3), (40, 3, 3)))
    # Without rotation only a_i - b_i and L0_i enter |p + a_i - b_i| - L0_i: three lost
    # directions (a_i + b_i), while the offset stays determined (a sphere fit).
    with pytest.raises(IdentifiabilityError, match="leg 1: 3 unidentifiable") as info:
        identify_paper(nominal, m, 42)
    assert "L0_1" not in str(info.value)


def test_iteration_limit_is_reported() -> None:
    nominal = default_design()
    rng = np.random.default_rng(54)
    m = measure(perturbed(nominal, 36, rng), *poses(nominal, 30, rng))
    result = identify_paper(nominal, m, 36, SolverOptions(max_iter=1))
    assert result.status == "max_iterations" and result.iterations == 1
