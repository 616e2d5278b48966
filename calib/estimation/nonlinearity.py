"""Whether the first-order std of a GLS estimate hold: a parametric bootstrap about it.

The reported std are those of the linearised problem, C = (A^T A)^-1 (A the whitened
Jacobian at the estimate). Where a parameter direction is weak (rail directions or motor
axes of a few mrad std on a small pose set) the model bends over the 1-sigma range: the
estimate's curvature bias and the second-order variance (the intrinsic curvature
met by the noise outside the model's tangent space) make the errors larger than the std.

The check: replicate data about the estimate, r*(theta) = r(theta) - r(theta_hat) + L eps
(eps standard normal in the whitened residuals' space, L the estimate's Cholesky factors),
each solved by Gauss-Newton from the estimate on the full nonlinear model. In a linear
model the deviations' Mahalanobis norms d^2 in C average the number of free unknowns p;
their mean over p is the factor by which the variance is understated (1 when the std hold).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError
from calib.estimation.core import covariance_at, gauss_newton_step, weighted_system
from calib.estimation.observation import ObservationModel, free_unknowns

E = TypeVar("E")
Array = NDArray[np.float64]
# Poses the check runs on: an even sample of larger sets. The excess variance of the
# second-order terms falls as 1/n at a fixed pose distribution: a sample's is scaled.
SAMPLE = 400
# Replicates: a first few, and the rest only when they spread wider than the std (most
# identifications are linear to far below the noise and stop after the first few).
FIRST, MORE = 6, 18
SCREEN = 1.1  # the first replicates' mean d^2 / p that calls for the rest
ITERATIONS = 3  # Gauss-Newton from the estimate: quadratic convergence from ~1 sigma
# Warn when the spread exceeds the std by 10 % (variance by 21 %); the 24 replicates'
# chi-square scatter of the mean d^2 / p is 3 sqrt(2 / (24 p)) <= 0.1 for p >= 36.
VARIANCE_LIMIT = 1.21
SEED = 20260  # fixed: the same data give the same warning


@dataclass(frozen=True)
class Spread:
    """The bootstrap about an estimate.

    Attributes:
        variance_ratio: mean d^2 / p of the replicates (1 for a linear model).
        worst: (P,) the replicates' RMS deviation over the reported std per unknown (0
            where the std is 0).
        replicates: how many were drawn.
        failed: replicates whose Gauss-Newton failed (the model's domain left).
    """

    variance_ratio: float
    worst: Array
    replicates: int
    failed: int


def bootstrap_spread(
    obs: ObservationModel[E, Any], estimate: E, variance_factor: float = 1.0
) -> Spread:
    """The parametric bootstrap of the module docstring about the GLS `estimate` of `obs`,
    its noise scaled by `variance_factor` (an assumed noise rescaled to the residuals):
    FIRST replicates, and MORE when those spread beyond SCREEN."""
    rng = np.random.default_rng(SEED)
    U, P = obs.gauge_basis(), len(obs.names)
    lin = obs.linearise(estimate)
    A = lin.whitened_jacobian.reshape(-1, P)
    std = np.sqrt(np.diag(covariance_at(obs, lin)[0]))  # the reported std
    deviations: list[Array] = []
    failed = 0
    for count in (FIRST, MORE):
        for _ in range(count):
            eps = rng.standard_normal(lin.residuals.shape) * np.sqrt(variance_factor)
            shift = (lin.cholesky @ eps[..., None])[..., 0] - lin.residuals
            try:
                deviations.append(_replicate(obs, estimate, lin, shift, U, P))
            except CalibError:
                failed += 1
        ratio = _variance_ratio(A, deviations, free_unknowns(obs))
        if ratio < SCREEN and not failed:
            break
    if not deviations:
        return Spread(np.inf, np.full(P, np.inf), failed, failed)
    rms = np.sqrt(np.mean(np.square(deviations), axis=0))
    worst = np.divide(rms, std, out=np.zeros(P), where=std > 0)
    return Spread(ratio, worst, len(deviations) + failed, failed)


def _variance_ratio(A: Array, deviations: list[Array], free: int) -> float:
    """Mean d^2 / p of the deviations (P,) in the covariance (A^T A)^-1 (gauge-fixed:
    deviations in the gauge's range have d^2 = |A d|^2)."""
    if not deviations:
        return float(np.inf)
    return float(np.mean([np.sum((A @ d) ** 2) for d in deviations])) / free


def _replicate(
    obs: ObservationModel[E, Any],
    estimate: E,
    lin: Any,
    shift: Array,
    U: Array | None,
    P: int,
) -> Array:
    """One replicate's solution minus the estimate (P,), the sum of its Gauss-Newton steps."""
    total = np.zeros(P)
    current, at = lin, estimate
    for _ in range(ITERATIONS):
        w = np.linalg.solve(current.cholesky, (current.residuals + shift)[..., None])[..., 0]
        step, _ = gauss_newton_step(w.reshape(-1), weighted_system(current, U, P, None)[1], U)
        at = obs.update(at, step)
        current = obs.linearise(at, current)
        total += step
    return total


def optimistic_std_warning(
    obs: ObservationModel[E, Any],
    estimate: E,
    inliers: NDArray[np.intp],
    variance_factor: float = 1.0,
) -> str | None:
    """The warning when the bootstrap about `estimate` on the poses `inliers` (an even
    sample of SAMPLE, its excess variance scaled to them) spreads beyond VARIANCE_LIMIT
    times the reported variance, None otherwise."""
    rows = inliers
    if rows.size > SAMPLE:
        rows = rows[np.linspace(0, rows.size - 1, SAMPLE).round().astype(np.intp)]
    sub = obs if rows.size == len(obs) else obs.subset(rows)
    try:
        found = bootstrap_spread(sub, estimate, variance_factor)
    except IdentifiabilityError:
        return None  # an even sample that does not determine the model tests nothing
    shrink = rows.size / inliers.size
    ratio = 1.0 + (found.variance_ratio - 1.0) * shrink
    if ratio < VARIANCE_LIMIT and not found.failed:
        return None
    worst = np.argsort(found.worst)[::-1][:3]
    named = ", ".join(f"{obs.names[k]} {1.0 + (found.worst[k] - 1.0) * shrink:.2g}x" for k in worst)
    failed = (
        f"; {found.failed} of {found.replicates} left the model's domain" if found.failed else ""
    )
    return (
        f"the std are optimistic: data replicated about the estimate spread "
        f"{np.sqrt(ratio):.2g}x wider than the std on average ({found.replicates} "
        f"replicates{failed}; widest {named}): the model bends over the 1-sigma range of "
        "its weak directions, so the errors exceed the first-order std. Poses over more "
        "of the workspace (calib plan) or less noise make the std hold"
    )
