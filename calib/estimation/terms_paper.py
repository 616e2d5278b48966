"""The paper's per-chain iterative least squares with the non-geometric terms (base frame).

The terms are per leg, so each chain keeps its own problem: leg i's unknowns are its
6, 7 or 8 geometric parameters and its coefficient of each term, its residuals
`r_ij = L0_i + s_i q_ij + sum_t c_ti z_tij - |l_ij|`, unweighted (the paper's
objective), stepped by the paper's own loop (calib.estimation.paper.iterate_chains). The
compliance covariate, the leg force, depends on every leg's geometry: it is recomputed
at each linearisation (calib.estimation.terms_model's fixed point). Parameter std per
chain: the chain's residual variance times (J_i^T J_i)^-1 at the solution, as
calib.estimation.paper reports them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError, DesignError
from calib.estimation.paper import SolverOptions, chain_names, iterate_chains
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import covariates_at
from calib.estimation.terms_model import TermModel, term_lengths
from calib.mechanism.design import N_LEGS, Design, Model, chain_indices, chain_size
from calib.mechanism.ik import chain_blocks, rotate_points, vector_norms
from calib.mechanism.terms import TermCoefficients, term_parameter_names
from calib.observations.poses import Measurements
from calib.statistics.rank import check_rank

Array = NDArray[np.float64]


class _TermChains:
    """The chains with their term coefficients (calib.estimation.paper.ChainSystem):
    chain parameters (6, k + terms), the coefficients last."""

    def __init__(self, nominal: Design, m: Measurements, model: Model, tm: TermModel) -> None:
        self.nominal, self.m, self.model, self.tm = nominal, m, model, tm
        self.JT = np.empty((N_LEGS, chain_size(model) + len(tm.terms), len(m)))

    def unpack(self, x: Array) -> tuple[Design, Array]:
        """The design and coefficients (6 * terms,) of per-chain unknowns x (6, k + terms)."""
        nt = len(self.tm.terms)
        theta = self.nominal.to_theta(self.model).copy()
        for i in range(N_LEGS):
            theta[chain_indices(i, self.model)] = x[i, : x.shape[1] - nt]
        try:
            design = self.nominal.with_theta(theta)
        except DesignError as exc:
            raise ConvergenceError(f"identification diverged ({exc})") from None
        return design, x[:, x.shape[1] - nt :].T.reshape(-1)

    def linearise(self, chains: Array) -> Array:
        """Residuals r (6, n) [m] at the chains; fills JT (6, k + terms, n)."""
        design, coeffs = self.unpack(chains)
        m = self.m
        p, R, q = m.positions, m.rotations, m.encoders
        Z = covariates_at(design, m, None, self.tm)
        legs = rotate_points(design.platform_joints, R) - design.base_joints[None] + p[:, None, :]
        lengths = vector_norms(legs)
        r: Array = design.leg_offsets + design.leg_scales * q + term_lengths(Z, coeffs) - lengths
        blocks = chain_blocks(legs / lengths[..., None], R, q, self.model)  # (n, 6, k)
        self.JT[:] = np.concatenate([blocks, Z], axis=2).transpose(1, 2, 0)
        return np.ascontiguousarray(r.T)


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
    system = _TermChains(nominal, m, model, tm)
    r = system.linearise(x)
    names = term_parameter_names(tm.terms)
    for i in range(N_LEGS):
        extra = tuple(names[N_LEGS * t + i] for t in range(nt))
        check_rank(system.JT[i].T, chain_names(i, model) + extra, f"leg {i + 1}")
    N = system.JT @ np.swapaxes(system.JT, 1, 2)
    x, r, trace, status = iterate_chains(system, x, r, N, None, opts)
    design, coeffs = system.unpack(x)
    n = len(m)
    dof = n - k - nt
    size = model + tm.size
    cov = np.zeros((size, size))
    s_all = []
    for i in range(N_LEGS):
        J = system.JT[i].T
        variance = float(r[i] @ r[i]) / dof if dof > 0 else np.nan
        inv = np.linalg.inv(J.T @ J)
        idx = np.concatenate([chain_indices(i, model), model + N_LEGS * np.arange(nt) + i])
        cov[np.ix_(idx, idx)] = variance * inv
        s_all.append(np.linalg.svd(J, compute_uv=False))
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
        residuals=np.ascontiguousarray(r.T),
        trace=tuple(trace),
        notes=(f"terms modelled: {', '.join(tm.terms)}",),
        terms=TermCoefficients.from_vector(tm.terms, coeffs),
        term_settings=tm.settings,
    )
