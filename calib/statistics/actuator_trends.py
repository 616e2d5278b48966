"""Do a chain's residuals follow its actuator beyond what the model's parameters take up?

A drive whose scale differs from the model's moves the chain's actuator joint by
`(1 + delta_i) q_i` while the model takes `q_i`: to first order the residuals gain
`delta_i dr/dq_i q_i`, the column B_i (n d,) of one relative scale per chain. On a PUS
machine the rail direction's columns (`s_i q_i n_i . t_k`) grow with q_i too and take up
most of a plain straight line of r_i against q_i, so the line alone misses the error.
This test asks instead what is left of B_i once the fitted model's own columns A (N, p)
are projected out (the added-variable test of linear regression): with `w` the
whitened residuals, `P = I - A (A^T A)^-1 A^T`,

    delta_i = (P B_i . P w) / |P B_i|^2,  t_i = delta_i |P B_i| / s_i,
    s_i^2 = (|P w|^2 - delta_i^2 |P B_i|^2) / (N - p - 1)

and t_i is Student-t with N - p - 1 dof for Gaussian residuals and a model without the
error, whatever the noise level (s_i is estimated from the residuals: an assumed noise
gives the same answer). Each chain is tested at alpha / 6 (Bonferroni): on data without
drive errors the probability that any chain is named is at most alpha. A chain whose
column the model holds (a drive scale already identified) is not tested.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import stdtrit

from calib.mechanism.design import N_LEGS

Array = NDArray[np.float64]
# |P B| below this fraction of |B|: the model's columns hold B (round-off is left).
_HELD = 1e-8
# A trend whose fitted part is below this many whitened units per residual (RMS) is
# round-off (noise-free data fit to 1e-13 m), not a drive error: a millionth of the noise.
NEGLIGIBLE_EFFECT = 1e-6


@dataclass(frozen=True)
class ActuatorTrend:
    """One chain's test: leg (1-based), the relative scale delta [-], t, its dof and the
    fitted part's RMS per residual (whitened: in units of the noise model's std)."""

    leg: int
    scale: float
    t: float
    dof: int
    effect: float


def actuator_trends(
    whitened: Array, model_columns: Array, scale_columns: Array
) -> list[ActuatorTrend]:
    """The added-variable test of each chain's scale column (module docstring).

    Args:
        whitened: (N,) whitened residuals at the fitted estimate.
        model_columns: (N, p) the whitened Jacobian in the free unknowns (gauge reduced).
        scale_columns: (N, 6) the whitened columns `dr/dq_i q_i` of one scale per chain.
    Returns the tests of the chains whose column the model does not hold.
    """
    Q, _ = np.linalg.qr(model_columns)
    w = whitened - Q @ (Q.T @ whitened)
    B = scale_columns - Q @ (Q.T @ scale_columns)
    dof = whitened.size - model_columns.shape[1] - 1
    S = float(w @ w)
    out: list[ActuatorTrend] = []
    if dof <= 0 or S <= 0:
        return out
    for i in range(N_LEGS):
        norm = float(np.linalg.norm(B[:, i]))
        if norm <= _HELD * float(np.linalg.norm(scale_columns[:, i])):
            continue
        projection = float(B[:, i] @ w) / norm
        rest = max(S - projection**2, 0.0)
        t = projection / np.sqrt(rest / dof) if rest > 0 else float(np.copysign(np.inf, projection))
        effect = abs(projection) / np.sqrt(whitened.size)
        out.append(ActuatorTrend(i + 1, projection / norm, float(t), dof, effect))
    return out


def significant_actuator_trends(trends: list[ActuatorTrend], alpha: float) -> list[ActuatorTrend]:
    """The chains whose |t| exceeds Student-t's two-sided alpha / 6 quantile and whose
    fitted part is more than round-off."""
    return [
        trend
        for trend in trends
        if abs(trend.t) > float(stdtrit(trend.dof, 1.0 - alpha / (2 * N_LEGS)))
        and trend.effect > NEGLIGIBLE_EFFECT
    ]
