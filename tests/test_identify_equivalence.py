"""The restructured paper method (normal-equation steps, one layout for the six chains)
gives the estimates of the previous implementation (per-chain QR steps) to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.paper import SolverOptions, _chain_theta, check_distinct_poses, identify_paper
from calib.mechanism.design import Design, Model, chain_indices, chain_size
from calib.mechanism.ik import inverse_kinematics
from calib.observations.noise import PoseNoise, sample_measurements
from tests.designs import DESIGNS
from tests.test_identify import perturbed, poses

Array = np.ndarray


def _linearise(
    chains: Array, template: Design, p: Array, R: Array, q: Array
) -> tuple[Array, Array]:
    """The previous calib.estimation.paper._linearise: r (6, n), J (6, n, k)."""
    k = chains.shape[1]
    a, b = chains[:, :3], chains[:, 3:6]
    L0 = chains[:, 6] if k >= 7 else template.leg_offsets
    s = chains[:, 7] if k == 8 else template.leg_scales
    legs = np.swapaxes(a @ np.swapaxes(R, -1, -2), 0, 1) + (p[None] - b[:, None])
    lengths = np.sqrt(np.einsum("inc,inc->in", legs, legs))
    r = L0[:, None] + s[:, None] * q.T - lengths
    u = legs / lengths[..., None]
    blocks = [-np.einsum("inc,ncd->ind", u, R), u]
    if k >= 7:
        blocks.append(np.ones((*u.shape[:2], 1)))
    if k == 8:
        blocks.append(q.T[..., None])
    return r, np.concatenate(blocks, axis=-1)


def previous_paper(
    nominal: Design, p: Array, R: Array, q: Array, model: Model
) -> tuple[Array, Array, float]:
    """theta, parameter std and condition number by the previous implementation."""
    opts = SolverOptions()
    chains = _chain_theta(nominal, model)
    r, J = _linearise(chains, nominal, p, R, q)
    previous = np.inf
    for _ in range(opts.max_iter):
        Q, Rf = np.linalg.qr(J)
        step = np.linalg.solve(Rf, -np.einsum("ink,in->ik", Q, r)[..., None])[..., 0]
        step_norm = float(np.linalg.norm(step))
        chains = chains + step
        r, J = _linearise(chains, nominal, p, R, q)
        if opts.stop(step_norm, previous):
            break
        previous = step_norm
    theta = np.zeros(model)
    std = np.zeros(model)
    _, Rf = np.linalg.qr(J)
    variance = np.einsum("in,in->i", r, r) / (p.shape[0] - chain_size(model))
    Rinv = np.linalg.inv(Rf)
    for i in range(6):
        idx = chain_indices(i, model)
        theta[idx] = chains[i]
        std[idx] = np.sqrt(variance[i] * np.sum(Rinv[i] ** 2, axis=1))
    s = np.linalg.svd(Rf, compute_uv=False)
    return theta, std, float(s.max() / s.min())


@pytest.mark.parametrize("name", sorted(DESIGNS))
@pytest.mark.parametrize("model", [36, 42, 48])
def test_estimates_equal_the_previous_implementation(name: str, model: Model) -> None:
    rng = np.random.default_rng(110 + model)
    nominal = DESIGNS[name]
    truth = perturbed(nominal, model, rng)
    p, R = poses(nominal, 50, rng)
    scale = float(np.mean(nominal.leg_offsets))
    noise = PoseNoise(1e-5 * scale, 5e-5)
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), noise, rng)
    check_distinct_poses(m, chain_size(model))
    result = identify_paper(nominal, m, model)
    theta, std, cond = previous_paper(nominal, m.positions, m.rotations, m.encoders, model)
    # 1e-12 relative to the parameters' size (joints ~ the machine, scales ~ 1).
    size = np.where(np.arange(model) < 42, scale, 1.0)
    assert np.max(np.abs(result.theta - theta) / size) <= 1e-12
    np.testing.assert_allclose(result.parameter_std, std, rtol=1e-10)
    np.testing.assert_allclose(result.condition_number, cond, rtol=1e-12)
