"""The paper's per-chain iterative least squares on any chain kind (base-frame poses).

As calib.estimation.paper for UPS: chain i's residual depends on its own parameters only,
so the problem splits into six unweighted least-squares problems of k = model / 6
parameters (the chain set's block, DESIGN.md "Other architectures"; with PUS drive
scales 10). Each iteration linearises every chain (calib.mechanism.chains parameter
blocks, unit vectors in the chart at the current chains) and takes the six Gauss-Newton
steps by batched normal equations; the std are the per-chain residual variance times
(J_i^T J_i)^-1 from the R factor at the solution.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError
from calib.estimation.paper import SolverOptions, chain_statistics
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.chains.interface import ChainSet, chain_index_table
from calib.mechanism.design import N_LEGS
from calib.observations.poses import Measurements
from calib.statistics.rank import check_rank

Array = NDArray[np.float64]


def identify_chains_paper(
    nominal: ChainSet, measurements: Measurements, options: SolverOptions | None = None
) -> IdentificationResult[Any]:
    """Per-chain iterative least squares from `nominal` (module docstring); the poses
    must be distinct (the caller checks). IdentifiabilityError names a lost direction."""
    opts = options or SolverOptions()
    p, R, q = measurements.positions, measurements.rotations, measurements.encoders
    index = chain_index_table(nominal)  # (6, k)
    names = nominal.parameter_names()
    chains = nominal
    JT = chains.parameter_blocks(p, R, q).transpose(1, 2, 0)  # (6, k, n)
    for i in range(N_LEGS):
        check_rank(JT[i].T, tuple(names[j] for j in index[i]), f"leg {i + 1}")
    r = chains.residuals(p, R, q).T  # (6, n)
    trace: list[IterationRecord] = []
    status, previous = Status.MAX_ITERATIONS, np.inf
    for it in range(1, opts.max_iter + 1):
        step = -np.linalg.solve(JT @ np.swapaxes(JT, 1, 2), JT @ r[..., None])[..., 0]
        step_norm = math.sqrt(float(np.sum(step**2)))
        if not math.isfinite(step_norm):
            raise ConvergenceError(
                f"identification diverged at iteration {it}: the parameter step is not finite"
            )
        sum_sq = float(np.sum(r**2))
        trace.append(IterationRecord(it, math.sqrt(sum_sq / r.size), step_norm, sum_sq))
        theta = chains.to_theta()
        theta[index] += step
        try:
            chains = chains.with_theta(theta)
        except (CalibError, ValueError) as exc:
            raise ConvergenceError(
                f"identification diverged at iteration {it} ({exc}): the data do not fit the "
                "nominal design (swapped or mislabelled encoder columns, wrong units?)"
            ) from None
        JT = chains.parameter_blocks(p, R, q).transpose(1, 2, 0)
        r = chains.residuals(p, R, q).T
        if opts.stop(step_norm, previous):
            status = Status.CONVERGED
            break
        previous = step_norm
    return _result(chains, JT, r, index, status, trace)


def _result(
    chains: ChainSet,
    JT: Array,
    r: Array,
    index: NDArray[np.intp],
    status: Status,
    trace: list[IterationRecord],
) -> IdentificationResult[Any]:
    """The result at `chains`: statistics from the blocks JT (6, k, n) and the residuals
    r (6, n) [m] there."""
    k, n = JT.shape[1], JT.shape[2]
    chain_cov, s, dof = chain_statistics(JT, r)
    cov = np.zeros((chains.model, chains.model))
    for i in range(N_LEGS):
        cov[np.ix_(index[i], index[i])] = chain_cov[i]
    return IdentificationResult(
        design=chains.design,
        model=chains.model,
        method="paper",
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(r**2))),
        parameter_std=np.sqrt(np.diag(cov)),
        covariance=cov,
        condition_number=float(s.max() / s.min()),
        residuals=np.ascontiguousarray(r.T),
        trace=tuple(trace),
        notes=()
        if dof > 0
        else (
            f"parameter_std unknown: {n} poses for {k} parameters per chain fit exactly "
            "and leave no residual to estimate the noise from; measure more poses",
        ),
    )
