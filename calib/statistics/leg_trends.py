"""Do a leg's residuals follow its displacement? Per-leg straight-line trends of the residuals.

With leg lengths `L_i = L0_i + s_i q_i`, a model whose scale s_model differs from the
machine's s_true leaves the residual

    r_ij ~ (s_true,i - s_model,i) q_ij + (L0_true,i - L0_model,i)

so a leg whose residuals grow with its displacement (a slope, in m per m of displacement)
has a scale the model lacks (try --model 48), and a constant offset without a slope is an
unmodelled L0 (try --model 42). For each leg i the weighted straight line
`r_ij = alpha_i + beta_i q_ij` is fitted over the poses j with weights 1 / variance_ij.

The scale of the noise is estimated from the scatter about each line (the reduced
chi-square of that fit, n - 2 dof), so that t = beta / std(beta) is Student-t with n - 2
dof for independent residuals whose variances are right up to a common factor per leg: a
noise model that is merely too optimistic (what calib.statistics.adequacy detects) does not make
every
leg's slope "significant". Residuals of one pose are correlated across legs, but each
leg's test uses that leg's residuals only, which are independent across poses; the
Bonferroni correction over the six legs holds whatever the correlation.

After an identification the residuals are partly projected: the fit absorbs the part of a
trend its parameters can express (with --model 48 the whole slope, with --model 42 the
whole offset, and part of either through the joint positions), and on trend-free residuals
the projection shrinks the line's coefficients more than the scatter. The test is then
conservative: a trend it reports is real, and a weak one may be missed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import stdtrit

from calib.errors import CalibError

N_LEGS = 6


@dataclass(frozen=True)
class LegTrend:
    """The weighted straight line through one leg's residuals against its displacement.

    Attributes:
        leg: leg number, 1-based.
        slope: beta, residual per unit displacement [m/m].
        slope_std: standard error of beta, scaled by the scatter about the line [m/m].
        t: slope / slope_std.
        offset: alpha, the line's residual at zero displacement [m].
        offset_t: offset over its standard error (same scaling).
    """

    leg: int
    slope: float
    slope_std: float
    t: float
    offset: float
    offset_t: float


def _ratio(value: float, std: float) -> float:
    # Residuals exactly on the line (no scatter at all) make any non-zero coefficient
    # infinitely significant and a zero one not at all.
    if std > 0:
        return value / std
    return 0.0 if value == 0 else float(np.copysign(np.inf, value))


def leg_trends(r: ArrayLike, q: ArrayLike, variance: ArrayLike) -> tuple[LegTrend, ...]:
    """Per-leg weighted straight-line fits r_ij = alpha_i + beta_i q_ij, legs 1..6.

    Args:
        r: (n, 6) residuals [m].
        q: (n, 6) drive displacements (encoder readings) [m].
        variance: (n, 6) residual variances [m^2] (e.g. the diagonals of C_j); only their
            ratios within a leg matter, the scale comes from the scatter.

    Raises CalibError on mismatched shapes, non-finite values, non-positive variances,
    fewer than 3 poses, or a leg whose displacement does not vary.
    """
    rr, qq, var = (np.asarray(x, dtype=float) for x in (r, q, variance))
    if rr.ndim != 2 or rr.shape[1] != N_LEGS or qq.shape != rr.shape or var.shape != rr.shape:
        raise CalibError(
            f"trends: residuals, displacements and variances must all be (n, 6), got "
            f"{rr.shape}, {qq.shape}, {var.shape}"
        )
    n = rr.shape[0]
    if n < 3:
        raise CalibError(f"trends: a line through {n} poses leaves no scatter; need >= 3")
    if not all(np.all(np.isfinite(x)) for x in (rr, qq, var)):
        raise CalibError("trends: residuals, displacements and variances must be finite")
    if np.any(var <= 0):
        raise CalibError("trends: variances must be positive")
    w = 1.0 / var
    sw = w.sum(axis=0)
    # Centre q at its weighted mean: slope and mean are then uncorrelated, and the sums
    # do not cancel when q sits far from 0.
    qbar = (w * qq).sum(axis=0) / sw
    rbar = (w * rr).sum(axis=0) / sw
    dq = qq - qbar
    sxx = (w * dq**2).sum(axis=0)
    # A weighted spread below 1e-12 of the mean displacement is round-off, not motion.
    flat = np.flatnonzero(sxx <= (1e-12 * np.abs(qbar)) ** 2 * sw)
    if flat.size:
        raise CalibError(
            f"trends: leg {int(flat[0]) + 1}'s displacement does not vary over the poses; "
            "no slope can be fitted"
        )
    slope = (w * dq * (rr - rbar)).sum(axis=0) / sxx
    offset = rbar - slope * qbar
    scatter = (w * (rr - rbar - slope * dq) ** 2).sum(axis=0) / (n - 2)
    slope_std = np.sqrt(scatter / sxx)
    offset_std = np.sqrt(scatter * (1.0 / sw + qbar**2 / sxx))
    return tuple(
        LegTrend(
            leg=i + 1,
            slope=float(slope[i]),
            slope_std=float(slope_std[i]),
            t=_ratio(float(slope[i]), float(slope_std[i])),
            offset=float(offset[i]),
            offset_t=_ratio(float(offset[i]), float(offset_std[i])),
        )
        for i in range(N_LEGS)
    )


def critical_t(n: int, alpha: float = 1e-3) -> float:
    """|t| above which a leg's coefficient is significant: Student-t(n - 2), two-sided,
    at alpha / 6 per leg (Bonferroni: the chance of flagging any leg is <= alpha)."""
    if n < 3:
        raise CalibError(f"trends: {n} poses leave no scatter about a line; need >= 3")
    if not 0 < alpha < 1:
        raise CalibError(f"trends: alpha must lie in (0, 1), got {alpha!r}")
    return float(stdtrit(n - 2, 1.0 - alpha / (2 * N_LEGS)))


def significant_trends(
    trends: tuple[LegTrend, ...], n: int, alpha: float = 1e-3
) -> tuple[LegTrend, ...]:
    """The legs whose slope is significant (|t| > critical_t(n, alpha)): missing scales.

    Args:
        trends: from `leg_trends`.
        n: the number of poses the trends were fitted over.
        alpha: family-wise false-alarm probability over the six legs.
    """
    limit = critical_t(n, alpha)
    return tuple(tr for tr in trends if abs(tr.t) > limit)


def significant_offsets(
    trends: tuple[LegTrend, ...], n: int, alpha: float = 1e-3
) -> tuple[LegTrend, ...]:
    """The legs with a significant offset but no significant slope: missing L0 terms."""
    limit = critical_t(n, alpha)
    return tuple(tr for tr in trends if abs(tr.offset_t) > limit and abs(tr.t) <= limit)


def leg_trend_messages(
    r: ArrayLike, q: ArrayLike, variance: ArrayLike, model: int, alpha: float
) -> tuple[str, ...]:
    """Per-leg messages where the leg residuals r (n, 6) [m] follow the displacement q
    (n, 6) [m] or (model 36, no offsets identified) carry an offset, at family-wise
    significance alpha; none when a leg does not move (nothing to say about its trend)."""
    n = np.shape(r)[0]
    try:
        trends = leg_trends(r, q, variance)
    except CalibError:
        return ()
    limit = critical_t(n, alpha)
    return tuple(_describe(t, model) for t in trends if _significant(t, model, limit))


def _significant(t: LegTrend, model: int, limit: float) -> bool:
    return abs(t.t) > limit or (model == 36 and abs(t.offset_t) > limit)


def _describe(t: LegTrend, model: int) -> str:
    if abs(t.t) > abs(t.offset_t) or model != 36:
        return (
            f"leg {t.leg}: residuals follow its displacement (slope {t.slope:.3g} m/m, "
            f"t = {t.t:.3g}): its scale s_{t.leg} is missing"
            + (" (try --model 48)" if model != 48 else " (or a non-linear drive error)")
        )
    return (
        f"leg {t.leg}: residuals carry an offset ({t.offset * 1e6:.3g} um, t = "
        f"{t.offset_t:.3g}): its offset L0_{t.leg} is missing (try --model 42)"
    )
