"""The paper's method as first implemented (per-chain QR steps): the reference that the
restructured method is checked against, in the tests and in benchmarks/bench_calib.py."""

from __future__ import annotations

import numpy as np

from calib.estimation.paper import SolverOptions, _chain_theta
from calib.mechanism.design import Design, Model, chain_indices, chain_size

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
