"""Variance-component estimation: the noise figures from the residuals (REML, Helmert-Förstner).

The residual covariance of pose j is a combination of K known cofactor blocks,

    C_j = sum_k sigma_k^2 Q_kj                                (d, d) [m^2], d = 6 or 3m

e.g. K = 3 with Q_pos = U U^T, Q_rot = W W^T and Q_enc = I (U, W the two 3-column blocks of
the pose-to-leg Jacobian J_x, see calib.statistics.fisher). For the linearised model r = J beta + e,
e ~ N(0, C), with J (6n, P) of full column rank, the restricted (residual) likelihood
depends on the data only through `P r`, where

    P = C^-1 - C^-1 J N^-1 J^T C^-1,     N = J^T C^-1 J,

and its score equations are `r^T P Q_k P r = tr(P Q_k)`. The Helmert-Förstner fixed point

    sigma_k^2 <- sigma_k^2 * (r^T P Q_k P r) / tr(P Q_k)

solves them. P J = 0, so `P r = C^-1 v` with v the GLS residual at the current sigmas:
r may be the residual at any parameter value of the linear model, and the iteration at a
fixed (r, J) re-fits the parameters implicitly. Everything is evaluated pose block by pose
block (P is never formed): with A_j = C_j^-1 J_j and H_j = A_j N^-1 A_j^T, the diagonal
block of P is C_j^-1 - H_j, so `tr(P Q_k) = sum_j tr((C_j^-1 - H_j) Q_kj)`.

The covariance of the estimates sigma^2 is the inverse of the REML information
`I_kl = 1/2 tr(P Q_k P Q_l)`, evaluated exactly: expanding P,

    2 I_kl = sum_j [tr(C_j^-1 Q_kj C_j^-1 Q_lj) - 2 tr(H_j Q_kj C_j^-1 Q_lj)]
             + tr(N^-1 M_k N^-1 M_l),        M_k = sum_j A_j^T Q_kj A_j   (P, P),

the last term being the only one that couples poses, through the (P, P) matrices.

A one-round update at the true sigmas is exactly unbiased (E[r^T P Q_k P r] =
tr(P Q_k P C) = tr(P Q_k) because P C P = P); the iterated estimate is unbiased to
first order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import CalibError

Array = NDArray[np.float64]

# A component whose share of tr(C) falls below this is dropped (held at 0): 1e-12 of the
# covariance changes the weighting by far less than the noise in any variance estimate,
# and keeping it would let the multiplicative update crawl towards 0 forever.
NEGLIGIBLE_SHARE = 1e-12
# tr(P Q_k) is a difference of two traces; below this fraction of the first, the fit has
# absorbed the component entirely (range(Q_k) inside range(J)): the data say nothing
# about it, and the ratio would be round-off over round-off.
ABSORBED_FRACTION = 1e-9
# Information matrices whose smallest eigenvalue is below this fraction of the largest
# belong to components the residuals cannot tell apart.
SEPARABLE = 1e-12


@dataclass(frozen=True, eq=False)
class VarianceComponents:
    """Estimated variance components and their precision.

    Attributes:
        sigma: (K,) standard deviations sqrt(sigma_k^2) [SI: m, rad, ... per component].
        std_error: (K,) standard error of sigma, std(sigma^2) / (2 sigma) (delta method);
            NaN where not estimable.
        variance: (K,) sigma_k^2 [SI^2].
        variance_std: (K,) standard error of sigma_k^2 from the inverse REML information
            at the estimate; NaN where not estimable.
        estimable: (K,) False where the component is held (zero cofactor, zero start,
            dropped on its way to 0, or absorbed by the parameters).
        iterations: fixed-point rounds taken.
        converged: the last round changed every estimable sigma_k^2 by <= tol (relative).
    """

    sigma: Array
    std_error: Array
    variance: Array
    variance_std: Array
    estimable: NDArray[np.bool_]
    iterations: int
    converged: bool

    def to_dict(self) -> dict[str, Any]:
        """Lists for the result JSON; unknown standard errors are null."""

        def listed(values: Array) -> list[float | None]:
            return [float(v) if np.isfinite(v) else None for v in values]

        return {
            "sigma": listed(self.sigma),
            "std_error": listed(self.std_error),
            "variance": listed(self.variance),
            "variance_std": listed(self.variance_std),
            "estimable": [bool(b) for b in self.estimable],
            "iterations": self.iterations,
            "converged": self.converged,
        }


@dataclass(frozen=True, eq=False)
class _Blocks:
    """The pose blocks of P at one sigma^2 (internal)."""

    Cinv: Array  # (n, 6, 6) C_j^-1
    H: Array  # (n, 6, 6) A_j N^-1 A_j^T
    A: Array  # (n, 6, P) C_j^-1 J_j
    Ninv: Array  # (P, P)
    Pr: Array  # (n, 6) the pose blocks of P r = C^-1 v


def _check(r: ArrayLike, J: ArrayLike, Q: ArrayLike, sigma2: ArrayLike) -> tuple[Array, ...]:
    rr, JJ, QQ, s2 = (np.asarray(x, dtype=float) for x in (r, J, Q, sigma2))
    # Blocks of d residuals per pose: 6 legs for a pose tracker, 3m for m point targets.
    if rr.ndim != 2 or rr.shape[1] < 1:
        raise CalibError(f"variance components: residuals must be (n, d), got {rr.shape}")
    n, d = rr.shape
    if JJ.ndim != 3 or JJ.shape[:2] != (n, d):
        raise CalibError(f"variance components: Jacobian must be ({n}, {d}, P), got {JJ.shape}")
    if QQ.ndim != 4 or QQ.shape[1:] != (n, d, d):
        raise CalibError(
            f"variance components: cofactors must be (K, {n}, {d}, {d}), got {QQ.shape}"
        )
    if s2.shape != (QQ.shape[0],):
        raise CalibError(
            f"variance components: {QQ.shape[0]} cofactors need ({QQ.shape[0]},) variances, "
            f"got {s2.shape}"
        )
    for name, x in (("residuals", rr), ("Jacobian", JJ), ("cofactors", QQ), ("variances", s2)):
        if not np.all(np.isfinite(x)):
            raise CalibError(f"variance components: the {name} are not all finite")
    if np.any(s2 < 0):
        raise CalibError(f"variance components: negative starting variance in {s2}")
    if d * n <= JJ.shape[2]:
        raise CalibError(
            f"variance components: {d * n} residuals leave no redundancy for "
            f"{JJ.shape[2]} parameters"
        )
    return rr, JJ, QQ, s2


def _blocks(r: Array, J: Array, Q: Array, sigma2: Array) -> _Blocks:
    C = np.einsum("k,knij->nij", sigma2, Q)
    C = 0.5 * (C + np.swapaxes(C, -1, -2))
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        L = np.full_like(C, np.nan)
    bad = ~np.all(np.isfinite(L), axis=(1, 2))
    if np.any(bad):
        raise CalibError(
            f"variance components: the covariance of pose {int(np.flatnonzero(bad)[0])} is "
            f"not positive definite at sigma^2 = {sigma2}: the remaining components cannot "
            "weight the residuals"
        )
    Linv = np.linalg.inv(L)
    Cinv = np.swapaxes(Linv, -1, -2) @ Linv
    A = Cinv @ J
    N = np.einsum("nip,niq->pq", J, A)
    # Column equilibration: J's columns may mix units (m/m, m/rad); the scaled normal
    # matrix has unit diagonal, so Cholesky fails only on a genuine rank loss.
    d = 1.0 / np.sqrt(np.diag(N))
    try:
        Ls = np.linalg.cholesky(d[:, None] * N * d[None, :])
    except np.linalg.LinAlgError:
        raise CalibError(
            "variance components: the Jacobian has not full column rank; restrict it to the "
            "identifiable parameter directions first"
        ) from None
    Lsinv = np.linalg.inv(Ls)
    Ninv = (d[:, None] * (Lsinv.T @ Lsinv)) * d[None, :]
    H = A @ Ninv @ np.swapaxes(A, -1, -2)
    beta = Ninv @ np.einsum("nip,ni->p", A, r)
    Pr = np.einsum("nij,nj->ni", Cinv, r) - A @ beta
    return _Blocks(Cinv, H, A, Ninv, Pr)


def _traces(b: _Blocks, Q: Array) -> tuple[Array, Array]:
    """tr(P Q_k) (K,) and its first term sum_j tr(C_j^-1 Q_kj) (K,)."""
    first = np.einsum("nij,knji->k", b.Cinv, Q)
    return first - np.einsum("nij,knji->k", b.H, Q), first


def _active(Q: Array, sigma2: Array) -> NDArray[np.bool_]:
    share = sigma2 * np.einsum("knii->k", Q)
    total = share.sum()
    nonzero: NDArray[np.bool_] = np.any(Q != 0, axis=(1, 2, 3)) & (sigma2 > 0)
    if total <= 0:
        return nonzero
    out: NDArray[np.bool_] = nonzero & (share > NEGLIGIBLE_SHARE * total)
    return out


def _update(r: Array, J: Array, Q: Array, sigma2: Array) -> tuple[Array, Array, NDArray[np.bool_]]:
    """One round on checked inputs: new sigma^2, tr(P Q_k) and the absorbed mask, (K,) each."""
    active = _active(Q, sigma2)
    b = _blocks(r, J, Q, np.where(active, sigma2, 0.0))
    traces, first = _traces(b, Q)
    quadratic = np.einsum("ni,knij,nj->k", b.Pr, Q, b.Pr)
    absorbed: NDArray[np.bool_] = traces <= ABSORBED_FRACTION * np.abs(first)
    update = active & ~absorbed
    new = np.where(active, sigma2, 0.0)
    # Q_k positive semi-definite makes both factors >= 0; the clamp guards round-off on a
    # component whose true value is 0.
    ratio = np.maximum(quadratic, 0.0) / np.where(update, traces, 1.0)
    new = np.where(update, sigma2 * ratio, new)
    new = np.where(_active(Q, new), new, 0.0)
    return new, traces, absorbed & active


def reml_update(r: ArrayLike, J: ArrayLike, Q: ArrayLike, sigma2: ArrayLike) -> tuple[Array, Array]:
    """One Helmert-Förstner (REML fixed-point) round.

    Args:
        r: (n, 6) residuals [m], at the GLS solution or at any parameter value of the
            linearised model (P r does not depend on which).
        J: (n, 6, P) residual Jacobian per pose, full column rank over all poses (restricted
            to the identifiable directions) [m per parameter unit].
        Q: (K, n, 6, 6) cofactor blocks, symmetric positive semi-definite
            [m^2 per unit of sigma_k^2].
        sigma2: (K,) current variances sigma_k^2 [SI^2], >= 0.

    Returns:
        The updated variances (K,) and the traces tr(P Q_k) (K,) at `sigma2`
        (`sigma_k^2 tr(P Q_k)` is component k's share of the redundancy 6n - P).
        Components with zero cofactor or zero variance stay 0; a component absorbed by the
        parameters (tr(P Q_k) ~ 0) keeps its value.

    Raises CalibError on malformed input, a covariance that is not positive definite, or a
    rank-deficient Jacobian.
    """
    rr, JJ, QQ, s2 = _check(r, J, Q, sigma2)
    new, traces, _ = _update(rr, JJ, QQ, s2)
    return new, traces


def reml_information(J: ArrayLike, Q: ArrayLike, sigma2: ArrayLike) -> Array:
    """The REML information I_kl = 1/2 tr(P Q_k P Q_l) (K, K) [1/SI^4] at `sigma2`, exactly.

    Args: as `reml_update` (J (n, 6, P), Q (K, n, 6, 6), sigma2 (K,)).
    """
    JJ = np.asarray(J, dtype=float)
    rr, JJ, QQ, s2 = _check(np.zeros(JJ.shape[:2]), JJ, Q, sigma2)
    return _information(_blocks(rr, JJ, QQ, s2), QQ)


def _information(b: _Blocks, Q: Array) -> Array:
    CQ = b.Cinv[None] @ Q  # (K, n, 6, 6) C_j^-1 Q_kj
    HQ = b.H[None] @ Q  # (K, n, 6, 6) H_j Q_kj
    local = np.einsum("knij,lnji->kl", CQ, CQ) - 2.0 * np.einsum("knij,lnji->kl", HQ, CQ)
    M = np.einsum("nip,kniq->kpq", b.A, Q @ b.A[None])
    X = b.Ninv[None] @ M  # (K, P, P) N^-1 M_k
    coupled = np.einsum("kpq,lqp->kl", X, X)
    info: Array = 0.5 * (local + coupled)
    return 0.5 * (info + info.T)


def estimate_components(
    r: ArrayLike,
    J: ArrayLike,
    Q: ArrayLike,
    sigma2_start: ArrayLike,
    tol: float = 1e-6,
    max_iter: int = 100,
) -> VarianceComponents:
    """Iterate `reml_update` at fixed (r, J) to convergence: the REML variance components.

    Args:
        r, J, Q: as `reml_update`: (n, 6) [m], (n, 6, P), (K, n, 6, 6).
        sigma2_start: (K,) starting variances [SI^2]; a component started at 0 stays 0.
            Any positive values of the right order serve (e.g. the assumed noise figures).
        tol: stop when every estimable sigma_k^2 changes by at most this fraction.
        max_iter: at most this many rounds; `converged` is False when they run out (a true
            component of 0 approached only geometrically is the usual cause).

    Raises CalibError on malformed input, a covariance that is not positive definite, a
    rank-deficient Jacobian, or components the residuals cannot tell apart.
    """
    rr, JJ, QQ, sigma2 = _check(r, J, Q, sigma2_start)
    if not tol > 0:
        raise CalibError(f"variance components: tol must be > 0, got {tol!r}")
    if max_iter < 1:
        raise CalibError(f"variance components: max_iter must be >= 1, got {max_iter!r}")
    converged = False
    iterations = 0
    absorbed = np.zeros(sigma2.shape, dtype=bool)
    while iterations < max_iter:
        iterations += 1
        new, _, absorbed = _update(rr, JJ, QQ, sigma2)
        moved = _active(QQ, new) & ~absorbed
        dropped = np.any(_active(QQ, sigma2) & (new == 0))
        change = np.abs(new - sigma2)[moved] / new[moved]
        sigma2 = new
        if not dropped and np.all(change <= tol):
            converged = True
            break
    estimable = _active(QQ, sigma2) & ~absorbed
    variance_std = np.full(sigma2.shape, np.nan)
    if np.any(estimable):
        info = _information(_blocks(rr, JJ, QQ, sigma2), QQ)[np.ix_(estimable, estimable)]
        eig = np.linalg.eigvalsh(info)
        if eig[0] <= SEPARABLE * eig[-1]:
            raise CalibError(
                f"variance components: components {np.flatnonzero(estimable).tolist()} cannot "
                "be told apart by these residuals (their cofactors are proportional on the "
                "residual space); hold one of them fixed"
            )
        variance_std[estimable] = np.sqrt(np.diag(np.linalg.inv(info)))
    sigma = np.sqrt(sigma2)
    with np.errstate(divide="ignore", invalid="ignore"):
        std_error = np.where(estimable, variance_std / (2.0 * sigma), np.nan)
    return VarianceComponents(
        sigma=sigma,
        std_error=std_error,
        variance=sigma2,
        variance_std=variance_std,
        estimable=estimable,
        iterations=iterations,
        converged=converged,
    )
