"""Variance-component estimation (calib.statistics.variance): blockwise algebra, accuracy, bias,
zeros."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.statistics.variance import estimate_components, reml_information, reml_update

Array = NDArray[np.float64]

# Tracker position [m], tracker orientation [rad], encoder [m]: each contributes a
# comparable share of C (1e-10, ~8e-11 and 2.5e-11 m^2 per leg with |W| ~ 0.3 m).
SIGMA = np.array([1e-5, 3e-5, 5e-6])


def cofactors(n: int, rng: np.random.Generator) -> tuple[Array, Array, Array]:
    """U (n, 6, 3) of unit rows, W (n, 6, 3) ~ 0.3 m and Q (3, n, 6, 6) = UU^T, WW^T, I.

    Shaped like the real blocks of J_x = [u_i, R a_i x u_i] for a 0.3 m platform.
    """
    U = rng.normal(size=(n, 6, 3))
    U /= np.linalg.norm(U, axis=-1, keepdims=True)
    W = 0.3 * rng.normal(size=(n, 6, 3))
    eye = np.broadcast_to(np.eye(6), (n, 6, 6))
    Q = np.stack([U @ np.swapaxes(U, -1, -2), W @ np.swapaxes(W, -1, -2), eye])
    return U, W, Q


def simulate(
    U: Array, W: Array, J: Array, sigma: Array, rng: np.random.Generator
) -> tuple[Array, Array]:
    """Residuals r = -J dtheta + e (n, 6) [m] with e ~ N(0, sum sigma_k^2 Q_k), and dtheta."""
    n, P = J.shape[0], J.shape[2]
    e = np.einsum("nij,nj->ni", U, rng.normal(0.0, sigma[0], (n, 3)))
    e += np.einsum("nij,nj->ni", W, rng.normal(0.0, sigma[1], (n, 3)))
    e += rng.normal(0.0, sigma[2], (n, 6))
    dtheta = rng.normal(0.0, 1e-3, (P,))
    r: Array = -J @ dtheta + e
    return r, dtheta


def gls_residuals(r: Array, J: Array, C: Array) -> Array:
    """v = r - J beta_hat (n, 6) [m] of the GLS fit of r = J beta + e, cov(e_j) = C_j."""
    Cinv = np.linalg.inv(C)
    A = Cinv @ J
    beta = np.linalg.solve(np.einsum("nip,niq->pq", J, A), np.einsum("nip,ni->p", A, r))
    v: Array = r - J @ beta
    return v


def dense_reference(r: Array, J: Array, Q: Array, sigma2: Array) -> tuple[Array, Array, Array]:
    """r^T P Q_k P r, tr(P Q_k) and 1/2 tr(P Q_k P Q_l) with the (6n, 6n) matrices formed."""
    K, n = Q.shape[:2]

    def block_diagonal(blocks: Array) -> Array:
        out = np.zeros((n, 6, n, 6))
        out[np.arange(n), :, np.arange(n), :] = blocks
        return out.reshape(6 * n, 6 * n)

    Qd = [block_diagonal(Q[k]) for k in range(K)]
    Cinv = np.linalg.inv(sum(s * q for s, q in zip(sigma2, Qd, strict=True)))
    Jd = J.reshape(6 * n, -1)
    P = Cinv - Cinv @ Jd @ np.linalg.solve(Jd.T @ Cinv @ Jd, Jd.T @ Cinv)
    Pr = P @ r.reshape(-1)
    quadratic = np.array([Pr @ q @ Pr for q in Qd])
    traces = np.array([np.trace(P @ q) for q in Qd])
    info = 0.5 * np.array([[np.trace(P @ a @ P @ b) for b in Qd] for a in Qd])
    return quadratic, traces, info


def test_blockwise_algebra_matches_the_dense_matrices() -> None:
    rng = np.random.default_rng(11)
    n, P = 8, 5
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    r, _ = simulate(U, W, J, SIGMA, rng)
    sigma2 = SIGMA**2 * np.array([1.3, 0.7, 2.0])  # not the truth: the algebra holds anywhere
    quadratic, traces, info = dense_reference(r, J, Q, sigma2)
    new, got_traces = reml_update(r, J, Q, sigma2)
    # The dense P is formed by inverting a (48, 48) C of condition ~1e2-1e3 and an (5, 5)
    # normal matrix; its round-off is ~cond * eps ~ 1e-13 relative, the blockwise one
    # likewise: 1e-9 relative leaves four orders of margin and still catches any wrong
    # term (a dropped N term changes the traces by ~P / (6n) ~ 10 %).
    assert np.allclose(got_traces, traces, rtol=1e-9, atol=0)
    assert np.allclose(new, sigma2 * quadratic / traces, rtol=1e-9, atol=0)
    assert np.allclose(reml_information(J, Q, sigma2), info, rtol=1e-9, atol=0)
    # tr(P C) = rank P = 6n - P exactly: the redundancy is shared out among the components.
    assert float(np.sum(sigma2 * got_traces)) == pytest.approx(6 * n - P, rel=1e-12)


def test_estimates_lie_within_their_standard_errors() -> None:
    rng = np.random.default_rng(12)
    n, P = 300, 36
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    r, _ = simulate(U, W, J, SIGMA, rng)
    start = np.full(3, 1e-10)
    v = gls_residuals(r, J, np.einsum("k,knij->nij", start, Q))
    vc = estimate_components(v, J, Q, start)
    assert vc.converged
    assert vc.iterations < 100
    assert np.all(vc.estimable)
    # With 1764 residual dof the REML estimate of sigma^2 is close to normal with the
    # inverse-information covariance: |z| <= 4 per component fails with probability 6e-5
    # each (2e-4 for the three), so a correct estimator passes this seed with certainty.
    z = (vc.variance - SIGMA**2) / vc.variance_std
    assert np.all(np.abs(z) <= 4.0), z
    assert np.allclose(vc.std_error, vc.variance_std / (2.0 * vc.sigma), rtol=1e-15)
    # P annihilates J: the raw residuals (not at the GLS solution) give the same estimate,
    # to the round-off of the two projections (1e-9 relative after ~30 rounds).
    raw = estimate_components(r, J, Q, start)
    assert np.allclose(raw.variance, vc.variance, rtol=1e-9, atol=0)
    # The last round moved by <= tol = 1e-6 and the fixed-point map contracts near its
    # fixed point, so one more round moves by less.
    again, _ = reml_update(v, J, Q, vc.variance)
    assert np.all(np.abs(again - vc.variance) <= 1e-6 * vc.variance)
    json.dumps(vc.to_dict(), allow_nan=False)


def test_monte_carlo_mean_is_unbiased_and_std_is_honest() -> None:
    rng = np.random.default_rng(13)
    n, P, trials = 60, 10, 150
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    start = np.full(3, 1e-10)
    estimates = np.empty((trials, 3))
    one_round = np.empty((trials, 3))
    reported = np.empty((trials, 3))
    for t in range(trials):
        r, _ = simulate(U, W, J, SIGMA, rng)
        vc = estimate_components(r, J, Q, start)
        assert vc.converged
        estimates[t], reported[t] = vc.variance, vc.variance_std
        one_round[t], _ = reml_update(r, J, Q, SIGMA**2)
    truth = SIGMA**2
    for sample in (estimates, one_round):
        # The mean of `trials` estimates has standard error std / sqrt(trials); 4 of them
        # per component. One round at the truth is exactly unbiased (P C P = P); the REML
        # iterate's bias is O(1/n) relative, ~0.05 of this band at n = 60, 150 trials
        # (measured: |mean - truth| <= 1.3 standard errors).
        sem = sample.std(axis=0, ddof=1) / np.sqrt(trials)
        assert np.all(np.abs(sample.mean(axis=0) - truth) <= 4.0 * sem)
    # The scatter of the estimates matches the reported inverse-information std: a sample
    # std of 150 near-normal draws has relative std 1 / sqrt(2 * 149) = 5.8 %, so 25 % is
    # over 4 of those.
    ratio = estimates.std(axis=0, ddof=1) / reported.mean(axis=0)
    assert np.all(np.abs(ratio - 1.0) <= 0.25), ratio


def test_zero_components_stay_zero_and_are_not_estimable() -> None:
    rng = np.random.default_rng(14)
    n, P = 100, 12
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    sigma = np.array([1e-5, 0.0, 5e-6])
    r, _ = simulate(U, W, J, sigma, rng)
    # No orientation cofactor at all (e.g. a point tracker): held at 0.
    Q0 = Q.copy()
    Q0[1] = 0.0
    vc = estimate_components(r, J, Q0, np.full(3, 1e-10))
    assert vc.variance[1] == 0.0
    assert vc.sigma[1] == 0.0
    assert vc.estimable.tolist() == [True, False, True]
    assert np.isnan(vc.std_error[1]) and np.isnan(vc.variance_std[1])
    assert vc.to_dict()["std_error"][1] is None
    # A component started at 0 stays 0 even with a non-zero cofactor.
    held = estimate_components(r, J, Q, np.array([1e-10, 0.0, 1e-10]))
    assert held.variance[1] == 0.0
    assert held.estimable.tolist() == [True, False, True]
    # Both describe the same model (the orientation term is absent either way).
    assert np.allclose(held.variance, vc.variance, rtol=1e-9)
    z = (vc.variance[[0, 2]] - sigma[[0, 2]] ** 2) / vc.variance_std[[0, 2]]
    assert np.all(np.abs(z) <= 4.0), z  # as above: 4 sigma per component


def test_a_component_that_vanishes_is_dropped() -> None:
    # Residuals with no encoder noise at all, estimated from a start with 10 % encoder
    # noise. Whether REML puts a true 0 on the boundary depends on the draw (about half
    # the time); on this seed it does: the fixed point shrinks the encoder term
    # geometrically, and once its share of C is negligible it is set to 0 and held.
    rng = np.random.default_rng(17)
    n, P = 200, 12
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    sigma = np.array([1e-5, 3e-5, 0.0])
    r, _ = simulate(U, W, J, sigma, rng)
    vc = estimate_components(r, J, Q, np.array([1e-10, 1e-10, 1e-11]))
    assert vc.converged
    assert vc.variance[2] == 0.0
    assert vc.estimable.tolist() == [True, True, False]
    z = (vc.variance[:2] - sigma[:2] ** 2) / vc.variance_std[:2]
    assert np.all(np.abs(z) <= 4.0), z  # 4 sigma per component, as above


def test_bad_inputs_raise() -> None:
    rng = np.random.default_rng(16)
    n, P = 10, 4
    U, W, Q = cofactors(n, rng)
    J = rng.normal(size=(n, 6, P))
    r, _ = simulate(U, W, J, SIGMA, rng)
    s2 = SIGMA**2
    # Blocks of any width d (6 legs, 3m point coordinates), but r, J and Q must agree.
    with pytest.raises(CalibError, match=r"Jacobian must be \(10, 5, P\)"):
        reml_update(r[:, :5], J, Q, s2)
    with pytest.raises(CalibError, match="variances"):
        reml_update(r, J, Q, s2[:2])
    with pytest.raises(CalibError, match="negative"):
        reml_update(r, J, Q, -s2)
    with pytest.raises(CalibError, match="full column rank"):
        reml_update(r, np.concatenate([J, J[..., :1]], axis=-1), Q, s2)
    with pytest.raises(CalibError, match="not positive definite"):
        reml_update(r, J, Q, np.array([s2[0], 0.0, 0.0]))  # U U^T alone has rank 3
    with pytest.raises(CalibError, match="told apart"):
        estimate_components(r, J, np.stack([Q[2], 2.0 * Q[2]]), s2[:2])
