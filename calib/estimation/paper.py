"""The paper's identification: per-chain iterative least squares (Eq. 3-4, Fig. 3).

Each leg's residual depends on its own parameters only, so the problem splits into six
independent problems of 6 parameters (a_i, b_i), 7 with L0_i (model 42) or 8 with L0_i
and s_i (model 48). Each iteration linearises every chain at the current estimate and
takes the least-squares step; it stops when the step is below tolerance.

In the tracker's frame the chains are no longer independent: every pose's platform pose
depends on the two measuring frames, shared by all legs. The paper's method then
alternates (block coordinate descent): register the frames with the geometry fixed
(calib.estimation.registration), convert the poses into the base frame, take the per-chain steps,
move the result into the gauge (calib.estimation.gauge), until the parameter change is below
tolerance. It converges, linearly, to the same solution as the paper's objective in the
base frame; its reported std treats the frames as known (they are not: the GLS method
identifies both jointly and reports honest gauge-fixed std).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError, DesignError, IdentifiabilityError
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.design import (
    N_LEGS,
    Design,
    Model,
    chain_indices,
    chain_size,
    check_model,
    parameter_names,
)
from calib.observations.poses import Measurements
from calib.statistics.rank import RANK_TOLERANCE, check_rank

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SolverOptions:
    """Stopping rules of the Gauss-Newton iterations.

    Attributes:
        xtol: stop when the parameter step norm is below this [m]; 1e-13 m is a few
            ulps of metre-scale coordinates, so noise-free data is solved to round-off.
        max_iter: give up (status "max_iterations") after this many steps.
    """

    xtol: float = 1e-13
    max_iter: int = 50

    def stop(self, step_norm: float, previous: float) -> bool:
        """True at xtol, or where the step no longer halves below 1e3 xtol (round-off).

        On a 3 m machine round-off alone makes steps of ~1e-13 m that never shrink.
        """
        return step_norm <= self.xtol or (
            step_norm <= 1e3 * self.xtol and step_norm > 0.5 * previous
        )

    def __post_init__(self) -> None:
        if not (self.xtol > 0 and np.isfinite(self.xtol)):
            raise CalibError(f"xtol: must be a positive number, got {self.xtol!r}")
        if self.max_iter < 1:
            raise CalibError(f"max_iter: must be >= 1, got {self.max_iter!r}")


def chain_names(leg: int, model: Model) -> tuple[str, ...]:
    """Parameter names of one chain (0-based leg)."""
    names = parameter_names(model)
    return tuple(names[k] for k in chain_indices(leg, model))


def check_distinct_poses(m: Measurements, needed: int, source: str = "measurements") -> None:
    """Raise if fewer than `needed` distinct poses are present (duplicates add nothing).

    Poses are compared rounded to 1e-12 (m, quaternion units): sorted lexicographically,
    distinct rows are the changes between neighbours (np.unique(axis=0) costs 5x more).
    """
    keys = np.round(np.concatenate([m.positions, m.quaternions], axis=1), 12)
    ordered = keys[np.lexsort(keys.T[::-1])]
    distinct = int(len(ordered) > 0) + int(np.count_nonzero(np.any(ordered[1:] != ordered[:-1], 1)))
    if distinct < needed:
        raise IdentifiabilityError(
            f"{source}: {distinct} distinct pose(s) ({len(m)} rows) cannot identify "
            f"{needed} parameters per chain; measure at least {needed} distinct poses"
        )


def _chain_theta(design: Design, model: Model) -> Array:
    """(6, 6|7|8) per-chain parameter rows [a_i, b_i(, L0_i(, s_i))]."""
    rows = np.concatenate([design.platform_joints, design.base_joints], axis=1)
    if model >= 42:
        rows = np.concatenate([rows, design.leg_offsets[:, None]], axis=1)
    if model == 48:
        rows = np.concatenate([rows, design.leg_scales[:, None]], axis=1)
    return rows


def _design_from_chains(chains: Array, template: Design) -> Design:
    k = chains.shape[1]
    offsets = chains[:, 6] if k >= 7 else template.leg_offsets
    scales = chains[:, 7] if k == 8 else template.leg_scales
    return Design(chains[:, 3:6], chains[:, :3], offsets, template.stroke, scales)


class _Chains:
    """The six chains' residuals and Jacobians at given chain parameters, for fixed poses.

    Everything that depends on the poses alone is arranged once per identification:
    R^T as one (3, 3n) matrix so that R_j a_i for all legs and poses is one BLAS product,
    and the constant Jacobian columns (L0: ones, s: q) are written once. Arrays are laid
    out (leg, component, pose) so each operation runs over contiguous rows of n.

    Args:
        p: (n, 3) positions [m]; R: (n, 3, 3) rotations; q: (n, 6) displacements [m].
        template: the design supplying L0 and s where the model does not estimate them.
        k: parameters per chain (6, 7 or 8).
    """

    def __init__(self, p: Array, R: Array, q: Array, template: Design, k: int) -> None:
        n = p.shape[0]
        self.n, self.k = n, k
        self._Rt = np.ascontiguousarray(R.transpose(2, 1, 0)).reshape(3, 3 * n)  # [d, c*n + j]
        self._minus_Rc = -np.ascontiguousarray(R.transpose(1, 2, 0))  # (3, 3, n): [c, d, j]
        self._pT = np.ascontiguousarray(p.T)  # (3, n)
        self._qT = np.ascontiguousarray(q.T)  # (6, n)
        self._L0, self._s = template.leg_offsets, template.leg_scales
        self.JT = np.empty((N_LEGS, k, n))  # (leg, parameter, pose): the transposed blocks
        if k >= 7:
            self.JT[:, 6] = 1.0
        if k == 8:
            self.JT[:, 7] = self._qT

    def linearise(self, chains: Array) -> Array:
        """Residuals r (6, n) [m] at chain parameters (6, k); fills self.JT (6, k, n).

        r_ij = L0_i + s_i q_ij - |p_j + R_j a_i - b_i|; dr/da_i = -u^T R_j, dr/db_i = u^T.
        """
        k, n, JT = self.k, self.n, self.JT
        legs = (chains[:, :3] @ self._Rt).reshape(N_LEGS, 3, n)  # R_j a_i
        legs += self._pT
        legs -= chains[:, 3:6, None]
        lengths = np.sqrt(np.einsum("icj,icj->ij", legs, legs))
        L0 = chains[:, 6] if k >= 7 else self._L0
        s = chains[:, 7] if k == 8 else self._s
        r: Array = L0[:, None] - lengths
        r += s[:, None] * self._qT
        u = np.divide(legs, lengths[:, None, :], out=JT[:, 3:6])
        np.einsum("icj,cdj->idj", u, self._minus_Rc, out=JT[:, :3])
        return r


def _normal_matrices(JT: Array) -> Array:
    """J_i^T J_i (6, k, k) of the chains' transposed Jacobians JT (6, k, n)."""
    out: Array = JT @ np.swapaxes(JT, 1, 2)
    return out


def _normal_steps(N: Array, JT: Array, r: Array) -> Array:
    """Gauss-Newton steps (6, k) minimising |J_i s_i + r_i| per chain, N = J^T J (6, k, k).

    By the normal equations (one batched product and one batched solve for the six
    chains): with per-chain condition numbers ~1e3 a step is off by ~1e-10 of itself,
    which the next iteration removes, so the iteration converges to the same least
    squares solution as by QR (the fixed point J^T r = 0 does not depend on the solver).
    """
    step: Array = np.asarray(np.linalg.solve(N, JT @ r[..., None])[..., 0], dtype=np.float64)
    return -step


def _rank_bound(N: Array) -> Array | None:
    """N^-1 (6, k, k) when every chain's J (J^T J = N) certainly has s_min / s_max >=
    RANK_TOLERANCE, else None ("check exactly" by SVD, not "rank deficient").

    cond_2(J)^2 = cond_2(N) <= |N|_F |N^-1|_F; below 1e12 the inverse is accurate to 1e-4
    and the round-off of forming N (~n eps |J|^2) cannot close a gap of 1e-12, so J is
    certainly far above the 1e-10 tolerance. The inverse also gives the first step.
    """
    with np.errstate(all="ignore"):
        try:
            inverse: Array = np.asarray(np.linalg.inv(N), dtype=np.float64)
        except np.linalg.LinAlgError:
            return None
        bound = np.sqrt(np.sum(N**2, axis=(1, 2)) * np.sum(inverse**2, axis=(1, 2)))
    return inverse if bool(np.all(bound <= 1e12)) else None


# (rows, columns) into the (model, model) covariance of the six (k, k) chain blocks.
_BLOCKS: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def _block_indices(model: Model) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    if model not in _BLOCKS:
        idx = np.stack([chain_indices(i, model) for i in range(N_LEGS)])  # (6, k)
        k = idx.shape[1]
        rows = np.broadcast_to(idx[:, :, None], (N_LEGS, k, k)).ravel()
        cols = np.broadcast_to(idx[:, None, :], (N_LEGS, k, k)).ravel()
        _BLOCKS[model] = (rows, cols)
    return _BLOCKS[model]


def identify_paper(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """Identify the geometry from measurements by per-chain iterative least squares.

    Starts from `nominal`; parameter standard deviations are the per-chain residual
    variance times (J_i^T J_i)^-1 at the solution. Raises IdentifiabilityError when the
    poses cannot determine some parameter direction, naming it, and ConvergenceError
    when the iteration diverges.
    """
    check_model(model)
    check_distinct_poses(measurements, chain_size(model))
    m = measurements
    return identify_chains(nominal, m.positions, m.rotations, m.encoders, model, options)


def identify_chains(
    nominal: Design,
    p: Array,
    R: Array,
    q: Array,
    model: Model = 36,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """`identify_paper` of poses p (n, 3) [m], R (n, 3, 3) and displacements q (n, 6) [m].

    For callers that repeat it on poses already checked for distinctness (the tracker
    frame's alternation): no Measurements, no quaternion round trip, no distinctness check.
    """
    opts = options or SolverOptions()
    n_chain = chain_size(model)
    system = _Chains(p, R, q, nominal, n_chain)
    chains = _chain_theta(nominal, model)
    r = system.linearise(chains)
    N, N_inv = _first_normal_matrices(system.JT, model)
    chains, r, trace, status = iterate_chains(system, chains, r, N, N_inv, opts)
    return _chains_result(nominal, system.JT, chains, r, model, status, trace)


def _first_normal_matrices(JT: Array, model: Model) -> tuple[Array, Array | None]:
    """The normal matrices (6, k, k) of the blocks JT (6, k, n) at the start and their
    inverses, None when a chain may be rank deficient: then IdentifiabilityError names
    the lost direction if one is."""
    n_chain, n = JT.shape[1], JT.shape[2]
    N = _normal_matrices(JT)
    N_inv = _rank_bound(N) if n >= n_chain else None
    if N_inv is None:
        # The exact check: one batched SVD; the named check only for a chain that fails it.
        J = np.swapaxes(JT, 1, 2)
        s_all = np.linalg.svd(J, compute_uv=False) if n >= n_chain else None
        for i in range(N_LEGS):
            if s_all is None or not s_all[i, -1] >= RANK_TOLERANCE * s_all[i, 0]:
                check_rank(J[i], chain_names(i, model), f"leg {i + 1}")
    return N, N_inv


class ChainSystem(Protocol):
    """Six chains' residuals at chain parameters (6, k), and their transposed Jacobian
    blocks JT (6, k, n) refilled in place by each linearise (_Chains; the paper's method
    with the non-geometric terms, calib.estimation.terms_paper)."""

    JT: Array

    def linearise(self, chains: Array) -> Array: ...


def iterate_chains(
    system: ChainSystem,
    chains: Array,
    r: Array,
    N: Array,
    N_inv: Array | None,
    opts: SolverOptions,
) -> tuple[Array, Array, list[IterationRecord], Status]:
    """Gauss-Newton steps of the six chains until the stopping rule: the chains (6, k), the
    residuals (6, n) [m] at them, the trace and the status; ConvergenceError on divergence."""
    JT = system.JT  # refilled in place by each linearise
    trace: list[IterationRecord] = []
    status = Status.MAX_ITERATIONS
    previous = np.inf
    for it in range(1, opts.max_iter + 1):
        if it > 1:
            step = _normal_steps(_normal_matrices(JT), JT, r)
        elif N_inv is not None:
            step = -(N_inv @ (JT @ r[..., None]))[..., 0]
        else:
            step = _normal_steps(N, JT, r)
        flat = step.ravel()
        step_norm = math.sqrt(float(flat @ flat))
        if not math.isfinite(step_norm):
            raise ConvergenceError(
                f"identification diverged at iteration {it}: the parameter step is not finite"
            )
        r_flat = r.ravel()
        sum_sq = float(r_flat @ r_flat)
        trace.append(IterationRecord(it, float(np.sqrt(sum_sq / r.size)), step_norm, sum_sq))
        chains = chains + step
        r = system.linearise(chains)
        if opts.stop(step_norm, previous):
            status = Status.CONVERGED
            break
        previous = step_norm
    if not np.all(np.isfinite(r)):
        raise ConvergenceError("identification diverged: the residuals are not finite")
    return chains, r, trace, status


def chain_statistics(JT: Array, r: Array) -> tuple[Array, Array, int]:
    """Per-chain covariance (6, k, k), the singular values of the block-diagonal
    Jacobian and the residual dof per chain, from the blocks JT (6, k, n) and the
    residuals r (6, n) [m] at a per-chain least-squares solution."""
    # The statistics from the R factor of QR at the solution (as accurate as the data).
    Rf = np.linalg.qr(np.swapaxes(JT, 1, 2), mode="r")
    dof = JT.shape[2] - JT.shape[1]
    # Per-chain residual variance; with exactly as many poses as parameters it is unknown.
    variance = np.einsum("in,in->i", r, r) / dof if dof > 0 else np.full(N_LEGS, np.nan)
    Rinv = np.linalg.inv(Rf)
    chain_cov: Array = variance[:, None, None] * (Rinv @ np.swapaxes(Rinv, -1, -2))
    # The full Jacobian is block diagonal in the chains: its singular values are theirs.
    s: Array = np.linalg.svd(Rf, compute_uv=False)
    return chain_cov, s, dof


def _chains_result(
    nominal: Design,
    JT: Array,
    chains: Array,
    r: Array,
    model: Model,
    status: Status,
    trace: list[IterationRecord],
) -> IdentificationResult:
    """The result at the chains (6, k): the design, and the statistics from the blocks JT
    (6, k, n) and the residuals r (6, n) [m] there."""
    n_chain, n = JT.shape[1], JT.shape[2]
    try:
        design = _design_from_chains(chains, nominal)
    except DesignError as exc:
        raise ConvergenceError(
            f"identification diverged ({exc}): the data do not fit the nominal design "
            "(swapped or mislabelled encoder columns, wrong units, wrong nominal?)"
        ) from None
    chain_cov, s, dof = chain_statistics(JT, r)
    cov = np.zeros((model, model))
    cov[_block_indices(model)] = chain_cov.ravel()
    r_nj = np.ascontiguousarray(r.T)
    return IdentificationResult(
        design=design,
        model=model,
        method="paper",
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(r_nj**2))),
        parameter_std=np.sqrt(np.diag(cov)),
        covariance=cov,
        condition_number=float(s.max() / s.min()),
        residuals=r_nj,
        trace=tuple(trace),
        notes=()
        if dof > 0
        else (
            f"parameter_std unknown: {n} poses for {n_chain} parameters per chain fit exactly "
            "and leave no residual to estimate the noise from; measure more poses",
        ),
    )
