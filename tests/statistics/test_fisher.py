"""Residual covariance, Fisher information and Cramer-Rao bound (calib.statistics.fisher,
calib.observations.noise)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError, InputError
from calib.mechanism.design import Design, default_design
from calib.mechanism.ik import inverse_jacobian, inverse_kinematics, residual_jacobian, residuals
from calib.mechanism.rotations import rpy_to_matrix
from calib.observations.noise import PoseNoise, noise_from_metadata, sample_measurements
from calib.statistics.fisher import (
    cramer_rao_bound,
    fisher_information,
    ols_covariance,
    residual_covariance,
    whitening,
)

Array = NDArray[np.float64]
NOISE = PoseNoise(2e-5, 1e-4, 1e-6)


def poses(n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n random poses within +-40 mm and +-0.1 rad of home."""
    p = np.array([0.0, 0.0, 0.6]) + rng.uniform(-0.04, 0.04, (n, 3))
    return p, rpy_to_matrix(rng.uniform(-0.1, 0.1, (n, 3)))


def perturbed(rng: np.random.Generator) -> Design:
    nominal = default_design()
    return nominal.with_theta(nominal.to_theta(42) + rng.normal(0.0, 1e-3, 42))


def test_residual_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(11)
    true = perturbed(rng)
    p, R = poses(3, rng)
    q = inverse_kinematics(true, p, R)
    draws = 20000
    L = whitening(residual_covariance(true, p, R, NOISE))
    # One batched draw: every pose repeated `draws` times.
    m = sample_measurements(
        np.tile(p, (draws, 1)), np.tile(R, (draws, 1, 1)), np.tile(q, (draws, 1)), NOISE, rng
    )
    r = residuals(true, m.positions, m.rotations, m.encoders).reshape(draws, 3, 6)
    white = np.linalg.solve(L[None], r[..., None])[..., 0]
    for j in range(3):
        S = white[:, j].T @ white[:, j] / draws
        # Entries of a white sample covariance have std 1/sqrt(N) (off-diagonal) and
        # sqrt(2/N) (diagonal); 5 of the larger is a bound no correct C exceeds by chance.
        # The first-order model's own error is O(sigma / leg length) ~ 1e-4, far smaller.
        assert np.max(np.abs(S - np.eye(6))) < 5 * np.sqrt(2 / draws)


def test_fisher_equals_errors_in_variables_information() -> None:
    # Joint information of (theta, poses) from observations (x_meas, q_meas), with the
    # poses eliminated by a Schur complement, must equal sum J^T C^-1 J (Woodbury).
    rng = np.random.default_rng(12)
    true = perturbed(rng)
    p, R = poses(10, rng)
    Jt = residual_jacobian(true, p, R, 42)
    Jx = inverse_jacobian(true, p, R)
    S_inv = np.linalg.inv(NOISE.pose_covariance())
    wq = NOISE.sigma_encoder**-2
    F = np.zeros((42, 42))
    for j in range(10):
        Ftt = wq * Jt[j].T @ Jt[j]
        Ftx = wq * Jt[j].T @ Jx[j]
        Fxx = S_inv + wq * Jx[j].T @ Jx[j]
        F += Ftt - Ftx @ np.linalg.solve(Fxx, Ftx.T)
    got = fisher_information(true, p, R, NOISE, 42)
    # Both are sums of the same quantities by different algebra: round-off only.
    assert np.allclose(got, F, rtol=1e-7, atol=1e-7 * np.abs(F).max())


def test_paper_estimator_covariance_is_no_better_than_the_bound() -> None:
    # Gauss-Markov: any linear unbiased estimator's covariance exceeds the GLS one.
    rng = np.random.default_rng(13)
    true = perturbed(rng)
    p, R = poses(40, rng)
    crb = cramer_rao_bound(true, p, R, NOISE, 36)
    ols = ols_covariance(true, p, R, NOISE, 36)
    eig = np.linalg.eigvalsh(ols - crb)
    assert eig.min() > -1e-9 * np.abs(eig).max()
    assert np.trace(ols) > 1.05 * np.trace(crb)


def test_translation_only_poses_are_unidentifiable() -> None:
    rng = np.random.default_rng(14)
    p, _ = poses(30, rng)
    R = np.broadcast_to(np.eye(3), (30, 3, 3))
    with pytest.raises(IdentifiabilityError, match=r"a1x \+ b1x|b1x \+ a1x|a1x - b1x|b1x - a1x"):
        cramer_rao_bound(default_design(), p, R, NOISE, 36)


def test_noise_that_cannot_weight_is_refused() -> None:
    rng = np.random.default_rng(15)
    p, R = poses(10, rng)
    with pytest.raises(CalibError, match="cannot weight"):
        fisher_information(default_design(), p, R, PoseNoise(1e-5, 0.0, 0.0))


def test_pose_noise_validation_and_metadata() -> None:
    noise = PoseNoise(1e-6, 5e-6, 1e-7)
    assert noise_from_metadata(noise.to_metadata()) == noise
    assert noise_from_metadata({"seed": 3}) is None
    # Only calib's own key is read: a simulator's sensor settings are provenance.
    sensors = {"tracker": {"position_sigma": 1e-5, "orientation_sigma": 5e-5}}
    assert noise_from_metadata(sensors) is None
    with pytest.raises(InputError, match="sigma_position"):
        PoseNoise(-1e-6, 0.0)
    with pytest.raises(InputError, match="sigma_rotation"):
        PoseNoise(1e-6, float("nan"))
    with pytest.raises(InputError, match=r"m\.meta\.json: .*sigma_rotation"):
        noise_from_metadata({"noise": {"sigma_position": 1e-6}}, "m.meta.json")
    with pytest.raises(InputError, match="unknown field"):
        noise_from_metadata({"noise": {"sigma_position": 1, "sigma_rotation": 1, "x": 1}})
    with pytest.raises(InputError, match="sigma_encoder"):
        noise_from_metadata({"noise": {"sigma_position": 1, "sigma_rotation": 1,
                                       "sigma_encoder": "big"}})  # fmt: skip
