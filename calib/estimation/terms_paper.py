"""The paper's per-chain iterative least squares with the non-geometric terms (base frame).

The terms are per leg, so each chain keeps its own problem: leg i's unknowns are its
6, 7 or 8 geometric parameters and its coefficient of each term, its residuals
`r_ij = L0_i + s_i q_ij + sum_t c_ti z_tij - |l_ij|`, unweighted (the paper's
objective). The compliance covariate, the leg force, depends on every leg's geometry: it
is recomputed at each iteration (calib.estimation.terms_gls's fixed point), the chains
stepped independently. Parameter std per chain: the chain's residual variance times
(J_i^T J_i)^-1 at the solution, as calib.estimation.paper reports them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError, DesignError
from calib.estimation.paper import SolverOptions, chain_names
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.estimation.terms_gls import TermModel, covariates_at, term_lengths
from calib.mechanism.design import N_LEGS, Design, Model, chain_indices, chain_size
from calib.mechanism.ik import chain_blocks, rotate_points, vector_norms
from calib.mechanism.terms import TermCoefficients, term_parameter_names
from calib.observations.poses import Measurements
from calib.statistics.rank import check_rank

Array = NDArray[np.float64]


def _system(
    design: Design, coeffs: Array, m: Measurements, model: Model, tm: TermModel
) -> tuple[Array, Array]:
    """Residuals r (n, 6) [m] and per-chain Jacobians (6, n, k + terms)."""
    p, R, q = m.positions, m.rotations, m.encoders
    Z = covariates_at(design, m, None, tm)
    legs = rotate_points(design.platform_joints, R) - design.base_joints[None] + p[:, None, :]
    lengths = vector_norms(legs)
    r: Array = design.leg_offsets + design.leg_scales * q + term_lengths(Z, coeffs) - lengths
    blocks = chain_blocks(legs / lengths[..., None], R, q, model)  # (n, 6, k)
    J = np.concatenate([blocks, Z], axis=2)
    return r, np.ascontiguousarray(np.swapaxes(J, 0, 1))


def _unpack(design: Design, model: Model, x: Array, nt: int) -> tuple[Design, Array]:
    """The design and coefficients (6 * terms,) of per-chain unknowns x (6, k + terms)."""
    theta = design.to_theta(model).copy()
    for i in range(N_LEGS):
        theta[chain_indices(i, model)] = x[i, : x.shape[1] - nt]
    coeffs = x[:, x.shape[1] - nt :].T.reshape(-1)
    return design.with_theta(theta), coeffs


def identify_paper_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    tm: TermModel,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """Per-chain least squares of theta and the terms from the nominal (module docstring)."""
    opts = options or SolverOptions()
    k, nt = chain_size(model), len(tm.terms)
    theta = nominal.to_theta(model)
    x = np.stack(
        [np.concatenate([theta[chain_indices(i, model)], np.zeros(nt)]) for i in range(N_LEGS)]
    )
    design, coeffs = nominal, np.zeros(tm.size)
    r, J = _system(design, coeffs, m, model, tm)
    names = term_parameter_names(tm.terms)
    for i in range(N_LEGS):
        extra = tuple(names[N_LEGS * t + i] for t in range(nt))
        check_rank(J[i], chain_names(i, model) + extra, f"leg {i + 1}")
    trace: list[IterationRecord] = []
    status, previous = Status.MAX_ITERATIONS, np.inf
    for it in range(1, opts.max_iter + 1):
        step = np.stack([np.linalg.lstsq(J[i], -r[:, i], rcond=None)[0] for i in range(N_LEGS)])
        norm = float(np.linalg.norm(step))
        if not np.isfinite(norm):
            raise ConvergenceError(f"identification diverged at iteration {it}")
        trace.append(IterationRecord(it, float(np.sqrt(np.mean(r**2))), norm, float(np.sum(r**2))))
        x = x + step
        try:
            design, coeffs = _unpack(nominal, model, x, nt)
        except DesignError as exc:
            raise ConvergenceError(f"identification diverged ({exc})") from None
        r, J = _system(design, coeffs, m, model, tm)
        if opts.stop(norm, previous):
            status = Status.CONVERGED
            break
        previous = norm
    n = len(m)
    dof = n - k - nt
    size = model + tm.size
    cov = np.zeros((size, size))
    s_all = []
    for i in range(N_LEGS):
        variance = float(r[:, i] @ r[:, i]) / dof if dof > 0 else np.nan
        inv = np.linalg.inv(J[i].T @ J[i])
        idx = np.concatenate([chain_indices(i, model), model + N_LEGS * np.arange(nt) + i])
        cov[np.ix_(idx, idx)] = variance * inv
        s_all.append(np.linalg.svd(J[i], compute_uv=False))
    s = np.concatenate(s_all)
    return IdentificationResult(
        design=design,
        model=model,
        method="paper",
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(r**2))),
        parameter_std=np.sqrt(np.diag(cov)),
        covariance=cov[:model, :model],
        condition_number=float(s.max() / s.min()),
        residuals=r,
        trace=tuple(trace),
        notes=(f"terms modelled: {', '.join(tm.terms)}",),
        terms=TermCoefficients.from_vector(tm.terms, coeffs),
        term_settings=tm.settings,
    )
