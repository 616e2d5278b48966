"""Detection of an unmodelled non-geometric term: one likelihood-ratio test per candidate.

At the fitted estimate of the model without terms, each candidate term (thermal,
backlash, compliance; calib.mechanism.terms) adds its six columns B (one coefficient per
leg) to the whitened Jacobian A. For a model linear in its parameters near the solution
the likelihood-ratio statistic of the extension is the drop of the weighted residual sum
of squares, `D = w^T P B (B^T P B)^-1 B^T P w` with `P = I - A (A^T A)^-1 A^T`. It is
judged by the F test `(D / 6) / ((S - D) / (N - p - 6))` (S the residual sum of squares,
N residuals, p unknowns), which holds whatever the noise level: an assumed noise gives
the same answer as the real one. Under the hypothesis of no term F follows F(6, N-p-6)
exactly for Gaussian noise and a covariate independent of it.

The columns are the leg-length columns of the extension (calib.estimation.terms_model):
`dr/dL_i z_i`, through the observation model's own derivative of its residuals in the
leg lengths (pose data: the identity; point data: through the forward kinematics), so
one test serves every instrument. Point residuals are not linear in the unknowns, but
over the few-um steps of a fitted campaign the Jacobian is constant to ~1e-6 relative:
the F distribution holds to that order.

The leg offsets and scales the model lacks (models 36, 42) join A as nuisance columns:
a residual that follows a leg's displacement is a missing scale (the per-leg trend test
names it), and the row-order motion direction correlates with the displacement.

Each candidate is tested at `alpha / candidates` (Bonferroni): on data without terms the
probability that any term is named is at most `alpha` (FALSE_ALARM, 1e-3, the adequacy
test's). A candidate whose fitted part is round-off (below NEGLIGIBLE_EFFECT of the noise
model's std per residual, as the actuator trend test's: noise-free data fit to 1e-15 m)
is not named, however small its p-value.

Covariates: the recorded ones when present (temp columns, dir1..dir6, mass column or
the nominal's load); otherwise a drift along the row order (the campaign's time) for
thermal, and each leg's direction of motion from the previous row for backlash.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray
from scipy.special import fdtrc

from calib.estimation.terms_model import (
    LegLengthModel,
    TermEstimate,
    TermLinearisation,
    TermObservations,
    term_jacobian,
)
from calib.mechanism.design import N_LEGS
from calib.mechanism.terms import Covariates, Load, TermSettings, pose_masses
from calib.statistics.actuator_trends import NEGLIGIBLE_EFFECT

Array = NDArray[np.float64]
E = TypeVar("E")
FALSE_ALARM = 1e-3
# The models without a scale of the actuator (UPS 36 and 42, PUS 54, RSS 66): the
# displacement is a nuisance column of the term tests. Every model holds the offset but
# UPS 36 (a chain's rod or crank parameters take it up).
WITHOUT_SCALES = frozenset({36, 42, 54, 66})


@dataclass(frozen=True)
class TermTest:
    """One candidate's test: the term, what its covariate was, F, its dof and p-value,
    and the fitted part's RMS per residual (whitened: in units of the noise model's std)."""

    term: str
    covariate: str
    f: float
    dof: int
    p_value: float
    effect: float

    def describe(self) -> str:
        """The warning's sentence naming the term and what to do."""
        return (
            f"the residuals follow {self.covariate} (likelihood-ratio F = {self.f:.3g} on "
            f"6 and {self.dof} dof, p = {self.p_value:.2g}): a {self.term} term is likely "
            f"missing, try --terms {self.term}"
        )


def candidate_covariates(
    covariates: Covariates | None,
    encoders: Array,
    forces: Callable[[Array, Load], Array | None],
    settings: TermSettings,
) -> list[tuple[str, str, Array]]:
    """(term, description, Z (n, 6)) of every candidate the data allow.

    `encoders` (n, 6) the readings in row order; `forces` the leg forces (n, 6) [N] of the
    pose masses (n,) [kg] and the load, asked for only when a load is carried (None: the
    model gives no statics, so no compliance candidate).
    """
    n = len(encoders)
    cov = covariates
    out: list[tuple[str, str, Array]] = []
    if cov is not None and cov.temperature is not None and np.ptp(cov.temperature) > 0:
        out.append(
            ("thermal", "the temperature column", cov.temperature - settings.temperature_ref)
        )
    elif n >= 3:
        drift = np.linspace(-0.5, 0.5, n)
        out.append(
            (
                "thermal",
                "a drift along the campaign (row order)",
                np.repeat(drift[:, None], N_LEGS, 1),
            )
        )
    if cov is not None and cov.direction is not None:
        out.append(("backlash", "each leg's approach direction (dir1..dir6)", cov.direction))
    elif n >= 3:
        step = np.diff(encoders, axis=0)
        d = np.where(np.vstack([step[:1], step]) >= 0, 1.0, -1.0)
        out.append(("backlash", "each leg's direction of motion from the previous row", d))
    mass = pose_masses(cov, settings, n)
    f = None if mass is None or not np.any(mass > 0) else forces(mass, settings.load or Load(0.0))
    if f is not None:
        out.append(("compliance", "the leg forces of the load", f))
    return out


def term_tests(
    obs: LegLengthModel[E, Any] | TermObservations[E, Any],
    estimate: E | TermEstimate[E],
    encoders: Array,
    settings: TermSettings,
) -> list[TermTest]:
    """The F test of each candidate term at the fitted `estimate` (module docstring).

    `obs`: an observation model that takes an additive leg length (pose or point data),
    or one already extended by terms (the others are the candidates); `encoders` (n, 6)
    its readings in row order. The candidate columns enter through the model's own
    leg-length derivative dr/dL, so the test is the same for every instrument.
    """
    lin = obs.linearise(estimate)  # type: ignore[arg-type]
    if isinstance(obs, TermObservations):
        if not isinstance(estimate, TermEstimate) or not isinstance(lin, TermLinearisation):
            raise TypeError("term tests: an extended model needs its extended estimate")
        base, at, base_lin, done = obs.base, estimate.base, lin.base, obs.tm.terms
    else:
        base, at, base_lin, done = obs, cast(E, estimate), lin, ()
    dL = base.leg_jacobian(at, base_lin)
    P = lin.whitened_jacobian.shape[-1]
    A = lin.whitened_jacobian.reshape(-1, P)
    U = obs.gauge_basis()
    if U is not None:
        A = A @ U
    n = len(encoders)
    # The leg offset and scale the model lacks join A: a residual that follows a leg's
    # displacement (a missing scale) is the per-leg trend test's to name, and the motion
    # direction along the rows correlates with the displacement.
    nuisance = [np.ones((n, N_LEGS))] if obs.model == 36 else []
    nuisance += [encoders] if obs.model in WITHOUT_SCALES else []
    if nuisance:
        A = np.concatenate([A, *(_whitened_legs(lin.cholesky, dL, z) for z in nuisance)], axis=1)
    w = lin.whitened.reshape(-1)
    Q, _ = np.linalg.qr(A)
    w_perp = w - Q @ (Q.T @ w)
    S = float(w_perp @ w_perp)
    dof = w.size - A.shape[1] - N_LEGS
    out: list[TermTest] = []
    if dof <= 0 or S <= 0:
        return out
    covariates = base.covariates
    for term, what, Z in candidate_covariates(
        covariates, encoders, lambda mass, load: base.load_forces(at, base_lin, mass, load),
        settings,
    ):  # fmt: skip
        if term in done:
            continue
        B = _whitened_legs(lin.cholesky, dL, Z)
        B_perp = B - Q @ (Q.T @ B)
        if np.linalg.matrix_rank(B_perp) < N_LEGS:
            continue  # absorbed by the model's own parameters: nothing to test
        coef, *_ = np.linalg.lstsq(B_perp, w_perp, rcond=None)
        fitted = B_perp @ coef
        D = float(fitted @ fitted)
        F = (D / N_LEGS) / ((S - D) / dof)
        p_value = float(fdtrc(N_LEGS, dof, F))
        out.append(TermTest(term, what, F, dof, p_value, float(np.sqrt(D / w.size))))
    return out


def _whitened_legs(cholesky: Array, leg_jacobian: Array | None, Z: Array) -> Array:
    """(n d, 6) whitened columns of six per-leg coefficients with covariate Z (n, 6):
    `leg_jacobian` dr/dL (n, d, 6), None for the identity (d = 6)."""
    J = term_jacobian(Z[:, :, None])
    if leg_jacobian is not None:
        J = leg_jacobian @ J
    out = np.asarray(np.linalg.solve(cholesky, J), dtype=np.float64)
    return out.reshape(-1, N_LEGS)


def missing_terms(tests: list[TermTest], alpha: float = FALSE_ALARM) -> list[TermTest]:
    """The candidates significant at alpha / len(tests) (family-wise alpha) whose fitted
    part is more than round-off, most first."""
    if not tests:
        return []
    level = alpha / len(tests)
    named = (t for t in tests if t.p_value < level and t.effect > NEGLIGIBLE_EFFECT)
    return sorted(named, key=lambda t: t.p_value)
