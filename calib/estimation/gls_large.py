"""GLS for many poses: normal equations accumulated chunk by chunk, memory bounded.

The dense path (calib.estimation.gls) keeps the whitened Jacobian of every pose, (6n, P) floats:
2.6 GB at 3e5 poses. Here the poses are visited in chunks of CHUNK: each chunk's
whitened Jacobian A_c and residuals w_c are formed, `N += A_c^T A_c` and `g += A_c^T w_c`
(about 2 P^2 flops per residual row), and dropped. The Gauss-Newton step solves
`N s = -g` by Cholesky, in the gauge subspace U with frames. Memory is the data plus one
chunk, whatever n; time is linear in n.

Accuracy: the normal equations square the condition number, so a step is accurate to
~eps cond(A)^2 relative (1e-8 for cond 1e4) instead of ~eps cond(A): Gauss-Newton's fixed
point does not depend on the step's accuracy, so the estimate is the dense path's to
round-off (tests compare them); rank deficiency is judged on the eigenvalues of N with a
tolerance squared accordingly (NORMAL_RANK_TOLERANCE).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError, IdentifiabilityError
from calib.estimation.core import Assembly, Fit, assemble
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
)
from calib.estimation.paper import SolverOptions
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import (
    N_FRAME,
    Estimate,
    frame_pose_derivatives,
    residuals_and_covariance,
    update_frames,
)
from calib.estimation.registration import FRAME_PARAMETER_NAMES
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.design import N_LEGS, Design, Model, chain_indices, parameter_names
from calib.mechanism.frames import Frames
from calib.mechanism.ik import chain_blocks, cross3
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_from_chi2
from calib.statistics.rank import describe_direction
from calib.statistics.small_cholesky import cholesky_inverse

Array = NDArray[np.float64]
CHUNK = 4096  # poses per chunk: 4096 x 6 x 60 doubles = 12 MB of Jacobian at most
# From this many poses on identify_gls takes this path: the dense one holds 6 n P doubles
# and is as fast at 2000 poses, 2.8x slower at 10000 (benchmarks/bench_gls_scale.py);
# below, its refined normal equations (QR on ill-conditioned sets) keep the full precision.
LARGE = 2000
# Singular values from eigenvalues of N are resolved to ~sqrt(eps) of the largest: a
# direction below 1e-7 of it is lost (the dense path's 1e-10 cannot be resolved here).
NORMAL_RANK_TOLERANCE = 1e-7
# A step is taken when the cost at the trial, with the trial's covariance, rises by less
# than this factor (see identify_gls_large).
_ACCEPT_RISE = 1.5


def chunks(n: int, chunk: int) -> Iterator[NDArray[np.intp]]:
    """The row indices of n poses, `chunk` at a time, in order."""
    for lo in range(0, n, chunk):
        yield np.arange(lo, min(lo + chunk, n))


def summed(
    size: int, parts: Iterable[tuple[Array, Array, float, float]], U: Array | None
) -> tuple[Array, Array, float, float]:
    """N (size, size), g, the cost and sum r^2 summed over the chunks' `parts`
    (chunk_normal_equations), then projected onto the gauge basis U when given."""
    N, g, cost, rss = np.zeros((size, size)), np.zeros(size), 0.0, 0.0
    for dN, dg, dcost, drss in parts:
        N += dN
        g += dg
        cost += dcost
        rss += drss
    if U is not None:
        return U.T @ N @ U, U.T @ g, cost, rss
    return N, g, cost, rss


def normal_equations(
    design: Design,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    U: Array | None,
    chunk: int = CHUNK,
) -> tuple[Array, Array, float, float]:
    """N (p, p), g (p,), the cost sum |w|^2 and sum r^2 [m^2], accumulated over chunks."""
    P = model + (0 if frames is None else N_FRAME)
    parts = (
        chunk_normal_equations(design, frames, m.subset(rows), model, noise)
        for rows in chunks(len(m), chunk)
    )
    return summed(P, parts, U)


def chunk_normal_equations(
    design: Design,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    terms: Array | None = None,
    term_length: Array | None = None,
) -> tuple[Array, Array, float, float]:
    """J^T C^-1 J (P, P), J^T C^-1 r (P,), r^T C^-1 r and r^T r over the poses of m.

    Uses the per-leg structure instead of the whitened Jacobian: leg i's row of J is b_i
    in its own chain, so the (i, l) chain block of the normal matrix is
    sum_j (C_j^-1)_il b_ji b_jl^T, and the frame columns are dense. `terms` (n, 6, t):
    the covariates of per-leg term coefficients (calib.estimation.terms_gls), whose
    columns follow theta (6 per term) and whose lengths `term_length` (n, 6) [m] join
    the residual.
    """
    r, C, p, R, Ra, u, _ = residuals_and_covariance(design, m, noise, frames, term_length)
    Linv = cholesky_inverse(C)
    Cinv = np.einsum("nki,nkj->nij", Linv, Linv)
    Cr = np.einsum("nij,nj->ni", Cinv, r)
    B = chain_blocks(u, R, m.encoders, model)  # (n, 6, k)
    nt = 0 if terms is None else terms.shape[2]
    if terms is not None:
        B = np.concatenate([B, terms], axis=2)
    n, _, k = B.shape
    model_terms = model + N_LEGS * nt
    P = model_terms + (0 if frames is None else N_FRAME)
    N = np.zeros((P, P))
    g = np.zeros(P)
    chains = [
        np.concatenate([chain_indices(i, model), model + N_LEGS * np.arange(nt) + i])
        for i in range(N_LEGS)
    ]
    for i in range(N_LEGS):
        Bi = B[:, i, :]  # (n, k)
        Y = (Cinv[:, i, :, None] * B).reshape(n, N_LEGS * k)  # Y[n, l, :] = Cinv_il b_l
        row = (Bi.T @ Y).reshape(k, N_LEGS, k)
        for l_leg in range(N_LEGS):
            N[np.ix_(chains[i], chains[l_leg])] = row[:, l_leg, :]
        g[chains[i]] = Bi.T @ Cr[:, i]
    if frames is not None:
        f0 = model_terms
        Jx = np.concatenate([u, cross3(Ra, u)], axis=-1)
        Jf = -(Jx @ frame_pose_derivatives(frames, p, R))  # (n, 6, 12)
        CJf = Cinv @ Jf
        N[f0:, f0:] = Jf.reshape(-1, N_FRAME).T @ CJf.reshape(-1, N_FRAME)
        for i in range(N_LEGS):
            block = B[:, i, :].T @ CJf[:, i, :]  # (k, 12)
            N[chains[i], f0:] = block
            N[f0:, chains[i]] = block.T
        g[f0:] = Jf.reshape(-1, N_FRAME).T @ Cr.reshape(-1)
    return N, g, float(np.sum(r * Cr)), float(np.sum(r**2))


def check_normal_rank(N: Array, names: tuple[str, ...], where: str, U: Array | None) -> Array:
    """Singular values (p,) of the whitened Jacobian from N; IdentifiabilityError if lost."""
    values, vectors = np.linalg.eigh(N)
    s: Array = np.sqrt(np.maximum(values, 0.0))[::-1]
    if not np.all(np.isfinite(s)) or s[0] == 0:
        raise IdentifiabilityError(f"{where}: the residual Jacobian is zero or not finite")
    lost = np.flatnonzero(s < NORMAL_RANK_TOLERANCE * s[0])
    if lost.size:
        V = vectors[:, ::-1]
        full = V if U is None else U @ V
        dirs = "; ".join(describe_direction(full[:, k], names) for k in lost)
        raise IdentifiabilityError(
            f"{where}: {lost.size} unidentifiable parameter direction(s): {dirs} (the poses "
            "do not vary enough: translation-only, too few distinct or duplicated poses)"
        )
    return s


S = TypeVar("S")


@dataclass(frozen=True, eq=False)
class ChunkedSolution(Generic[S]):
    """Where the chunked Gauss-Newton ended: the estimate, the normal equations there
    (N, g, cost, sum r^2), how and the trace."""

    estimate: S
    normal: tuple[Array, Array, float, float]
    status: Status
    trace: tuple[IterationRecord, ...]


def chunked_gauss_newton(
    normal: Callable[[S], tuple[Array, Array, float, float]],
    update: Callable[[S, Array], S],
    start: S,
    names: tuple[str, ...],
    U: Array | None,
    rows: int,
    options: SolverOptions,
    what: str,
) -> ChunkedSolution[S]:
    """Gauss-Newton on normal equations accumulated in chunks (`normal` of an estimate:
    N, g in the gauge subspace U, the cost and sum r^2; `update` an estimate by a full
    step; `rows` residuals in all), from `start`; rank checked on the first N, naming
    the lost directions of `what`."""
    estimate = start
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    N, g, cost, rss = normal(estimate)
    check_normal_rank(N, names, what, U)
    for it in range(1, options.max_iter + 1):
        step = np.asarray(-np.linalg.solve(N, g), dtype=np.float64)
        if U is not None:
            step = U @ step
        norm = float(np.linalg.norm(step))
        trace.append(IterationRecord(it, float(np.sqrt(rss / rows)), norm, cost))
        # The next pass's cost (at the trial, with its own covariance) is the acceptance
        # test: one pass per step instead of two. The covariance moves with the estimate,
        # so a good step may raise that cost a little; a runaway step raises it by orders.
        t = 1.0
        for _ in range(30):
            try:
                trial = update(estimate, t * step)
                new = normal(trial)
            except CalibError:
                t *= 0.5
                continue
            if new[2] <= _ACCEPT_RISE * cost or t * norm <= options.xtol:
                break
            t *= 0.5
        else:
            raise ConvergenceError(
                f"identification diverged at iteration {it}: no fraction of the step reduces "
                "the residuals"
            )
        estimate = trial
        N, g, cost, rss = new
        if options.stop(norm, previous):
            status = Status.CONVERGED
            break
        previous = norm
    return ChunkedSolution(estimate, (N, g, cost, rss), status, tuple(trace))


def identify_gls_large(
    nominal: Design,
    start: tuple[Design, Frames | None],
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    options: SolverOptions,
    chunk: int = CHUNK,
) -> IdentificationResult:
    """Chunked GLS from `start` (the nominal and, in the tracker frame, registered frames)."""
    frames = start[1]
    U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
    names = parameter_names(model) + (FRAME_PARAMETER_NAMES if frames is not None else ())

    def normal(e: tuple[Design, Frames | None]) -> tuple[Array, Array, float, float]:
        return normal_equations(e[0], e[1], m, model, noise, U, chunk)

    def update(e: tuple[Design, Frames | None], step: Array) -> tuple[Design, Frames | None]:
        design = e[0].with_theta(e[0].to_theta(model) + step[:model])
        return design, None if e[1] is None else update_frames(e[1], step[model:])

    found = chunked_gauss_newton(
        normal, update, start, names, U, 6 * len(m), options, "measurements (joint GLS)"
    )
    N, _, cost, _ = found.normal
    design, frames = found.estimate
    return _finish(
        nominal, design, frames, m, model, noise, found.status, found.trace, U, chunk, (N, cost)
    )


def _finish(
    nominal: Design,
    design: Design,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    status: Status,
    trace: tuple[IterationRecord, ...],
    U: Array | None,
    chunk: int,
    last: tuple[Array, float],
) -> IdentificationResult:
    N, cost = last  # at `design`: in the base frame there is no gauge to move to
    if frames is not None:
        G, H = gauge_transforms(design, nominal)
        design, frames = design_in_gauge(design, G, H), frames_in_gauge(frames, G, H)
        N, _, cost, _ = normal_equations(design, frames, m, model, noise, U, chunk)
    names = parameter_names(model) + (FRAME_PARAMETER_NAMES if frames is not None else ())
    s = check_normal_rank(N, names, "measurements", U)
    cov_u = np.asarray(np.linalg.inv(N), dtype=np.float64)
    cov = cov_u if U is None else U @ cov_u @ U.T
    residuals = np.concatenate(
        [residuals_and_covariance(design, m.subset(sl), noise, frames)[0]
         for sl in chunks(len(m), chunk)]
    )  # fmt: skip
    dof = 6 * len(m) - N.shape[0]
    fit = adequacy_from_chi2(cost, dof) if dof > 0 else None
    obs = PoseObservations(nominal, m, model, noise, tracker=frames is not None)
    note = f"normal equations accumulated over {len(m)} poses in chunks of {chunk}"
    rms = float(np.sqrt(np.mean(residuals**2)))
    return assemble(
        obs, Estimate(design, frames), Fit("gls", status, trace, notes=(note,)),
        Assembly(cov, s, residuals, rms, fit),
    )  # fmt: skip
