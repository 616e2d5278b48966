"""Derivatives of every chain kind against central differences, and the parameters' rank.

Step from round-off: a central difference of a residual of size ~L (the machine size)
has truncation error h^2 |r'''| / 6 ~ h^2 / L and round-off eps L / h; h = eps^(1/3) L
balances them at ~eps^(2/3) ~ 4e-11 (dimensionless derivatives). The tolerance 1e-9
leaves a factor 25 for the constants (the third derivatives of |d| grow as 1 / |d|^2).
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.mechanism.chains.interface import ChainSet, dense_jacobian
from calib.mechanism.rotations import rotvec_to_matrix, skew
from tests.chain_sets import chain_poses, nominal_sets, perturbed, size

EPS = float(np.finfo(float).eps)
H = EPS ** (1.0 / 3.0)
TOL = 1e-9
SETS = nominal_sets()


def _sample(name: str, seed: int) -> tuple[ChainSet, np.ndarray, np.ndarray, np.ndarray]:
    chains = perturbed(SETS[name], seed)
    p, R = chain_poses(chains, 8, np.random.default_rng(seed))
    q = chains.inverse_kinematics(p, R)
    return chains, p, R, q


@pytest.mark.parametrize("name", sorted(SETS))
def test_pose_jacobian_matches_central_differences(name: str) -> None:
    chains, p, R, q = _sample(name, 11)
    J = chains.pose_jacobian(p, R, q)
    h_p, h_phi = H * size(chains), H
    for k in range(6):
        dp = np.zeros(3)
        if k < 3:
            dp[k] = h_p
            plus = chains.residuals(p + dp, R, q)
            minus = chains.residuals(p - dp, R, q)
            col = (plus - minus) / (2 * h_p)
        else:
            w = np.zeros(3)
            w[k - 3] = h_phi
            plus = chains.residuals(p, rotvec_to_matrix(w) @ R, q)
            minus = chains.residuals(p, rotvec_to_matrix(-w) @ R, q)
            col = (plus - minus) / (2 * h_phi) / size(chains)
            J_k = J[..., k] / size(chains)
            np.testing.assert_allclose(J_k, col, rtol=0, atol=TOL)
            continue
        np.testing.assert_allclose(J[..., k], col, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", sorted(SETS))
def test_actuator_derivative_matches_central_differences(name: str) -> None:
    chains, p, R, q = _sample(name, 12)
    unit = 1.0 if chains.architecture == "RSS" else size(chains)  # q in rad or m
    h = H * unit
    D = chains.actuator_derivative(p, R, q)
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        col = (chains.residuals(p, R, q + e) - chains.residuals(p, R, q - e)) / (2 * h)
        expected = np.zeros_like(col)
        expected[:, i] = D[:, i]
        np.testing.assert_allclose(col * unit / size(chains), expected * unit / size(chains),
                                   rtol=0, atol=TOL)  # fmt: skip


@pytest.mark.parametrize("name", sorted(SETS))
def test_parameter_jacobian_matches_central_differences(name: str) -> None:
    chains, p, R, q = _sample(name, 13)
    J = dense_jacobian(chains, p, R, q)
    theta = chains.to_theta()
    np.testing.assert_array_equal(chains.with_theta(theta).to_theta(), theta)
    names = chains.parameter_names()
    for k, label in enumerate(names):
        # Lengths step by h L; angles, chart coordinates and scales by h. Columns compared
        # as dimensionless (times the step unit over the residual's scale L).
        metres = label[0] in "abrl" and not label.startswith("phi")
        unit = size(chains) if metres else 1.0
        h = H * unit
        step = np.zeros_like(theta)
        step[k] = h
        plus = chains.with_theta(theta + step).residuals(p, R, q)
        minus = chains.with_theta(theta - step).residuals(p, R, q)
        col = (plus - minus) / (2 * h)
        scale = unit / size(chains)
        np.testing.assert_allclose(J[..., k] * scale, col * scale, rtol=0, atol=TOL,
                                   err_msg=f"{name}: parameter {label}")  # fmt: skip


@pytest.mark.parametrize("name", sorted(SETS))
def test_parameters_have_full_rank_in_the_base_frame(name: str) -> None:
    """Poses measured in the base frame fix both frames: no gauge, rank = model.

    Chain i's residual involves only its own parameters, so the rank is six times the
    rank of one chain's block. PUS: the carriage points b + s q e trace a line with known
    q (b, e, s fixed by it) and the rod closes to a generic moving point P_j = p_j + R_j a
    (a, l): 9, 10 with s. RSS: the tips trace a circle arc at known angles, which fixes
    its centre b, axis w, radius r and phase phi0 (7), plus a and l: 11. With frames
    free 12 more directions (base and platform rigid motions) would be lost.
    """
    chains = perturbed(SETS[name], 21)
    p, R = chain_poses(chains, 60, np.random.default_rng(21))
    q = chains.inverse_kinematics(p, R)
    J = dense_jacobian(chains, p, R, q).reshape(-1, chains.model)
    J /= np.linalg.norm(J, axis=0)  # equilibrated columns: units do not decide rank
    s = np.linalg.svd(J, compute_uv=False)
    # Round-off puts a lost direction at ~eps * sqrt(rows) ~ 1e-14 of the largest value.
    rank = int(np.sum(s > 1e-10 * s[0]))
    assert rank == chains.model, (rank, s[-3:] / s[0])
    # The same test sees a lost direction: poses that never move the actuators of leg 1
    # leave its rail (PUS), axis and radius (RSS) or scale (UPS) unseen.
    q_fixed = q.copy()
    q_fixed[:, 0] = q[0, 0]
    J0 = dense_jacobian(chains, p, R, q_fixed)[:, 0].reshape(-1, chains.model)
    cols = chains.chain_indices(0)
    block = J0[:, cols] / np.linalg.norm(J0[:, cols], axis=0)
    s0 = np.linalg.svd(block, compute_uv=False)
    assert int(np.sum(s0 > 1e-10 * s0[0])) < cols.size


def _rank(J: np.ndarray) -> int:
    J = J / np.linalg.norm(J, axis=0)
    s = np.linalg.svd(J, compute_uv=False)
    return int(np.sum(s > 1e-10 * s[0]))


@pytest.mark.parametrize("name", sorted(SETS))
def test_frames_free_lose_exactly_twelve_directions(name: str) -> None:
    """With the base and platform frames unknown (a tracker in its own frame), moving
    either frame and every joint with it changes no residual: the 12 frame columns lie
    in the span of theta's, so the rank of [J_theta, J_base, J_platform] stays `model`.
    (RSS too: a turned axis w projects the fixed crank reference elsewhere about w, which
    the crank offset phi0 absorbs.) Base twist xi_b: T_bp <- exp(-xi_b) T_bp, so
    dx = (-rho + p x omega, -omega); platform twist: T_bp <- T_bp exp(-xi_p), dx = -R xi_p.
    """
    chains = perturbed(SETS[name], 23)
    p, R = chain_poses(chains, 60, np.random.default_rng(23))
    q = chains.inverse_kinematics(p, R)
    n = p.shape[0]
    Jx = chains.pose_jacobian(p, R, q)
    to_base = np.zeros((n, 6, 6))
    to_base[:, :3, :3] = -np.eye(3)
    to_base[:, :3, 3:] = skew(p)
    to_base[:, 3:, 3:] = -np.eye(3)
    to_platform = np.zeros((n, 6, 6))
    to_platform[:, :3, :3] = -R
    to_platform[:, 3:, 3:] = -R
    J = np.concatenate(
        [dense_jacobian(chains, p, R, q), Jx @ to_base, Jx @ to_platform], axis=2
    ).reshape(6 * n, -1)
    assert _rank(J[:, : chains.model]) == chains.model
    assert _rank(J) == chains.model
    # Either frame alone is a gauge too: its 6 columns add nothing.
    assert _rank(J[:, : chains.model + 6]) == chains.model


@pytest.mark.parametrize("name", sorted(SETS))
def test_linearisation_is_the_four_evaluations_at_once(name: str) -> None:
    """The shared-state evaluation gives each method's numbers, bit for bit."""
    chains = SETS[name]
    p, R = chain_poses(chains, 20, np.random.default_rng(4))
    q = chains.inverse_kinematics(p, R) + 1e-4
    together = chains.linearisation(p, R, q)
    apart = (
        chains.residuals(p, R, q),
        chains.pose_jacobian(p, R, q),
        chains.actuator_derivative(p, R, q),
        chains.parameter_blocks(p, R, q),
    )
    for a, b in zip(together, apart, strict=True):
        np.testing.assert_array_equal(a, b)
