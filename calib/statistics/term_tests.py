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

The leg offsets and scales the model lacks (models 36, 42) join A as nuisance columns:
a residual that follows a leg's displacement is a missing scale (the per-leg trend test
names it), and the row-order motion direction correlates with the displacement.

Each candidate is tested at `alpha / candidates` (Bonferroni): on data without terms the
probability that any term is named is at most `alpha` (FALSE_ALARM, 1e-3, the adequacy
test's).

Covariates: the recorded ones when present (temp columns, dir1..dir6, mass column or
the nominal's load); otherwise a drift along the row order (the campaign's time) for
thermal, and each leg's direction of motion from the previous row for backlash.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import fdtrc

from calib.estimation.problem import N_FRAME, Linearisation, base_poses, linearise
from calib.estimation.terms_gls import TermLinearisation, TermModel, linearise_terms
from calib.mechanism.design import N_LEGS, Design, Model
from calib.mechanism.frames import Frames
from calib.mechanism.terms import Load, TermSettings, leg_forces, pose_masses
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

Array = NDArray[np.float64]
FALSE_ALARM = 1e-3


@dataclass(frozen=True)
class TermTest:
    """One candidate's test: the term, what its covariate was, F, its dof and p-value."""

    term: str
    covariate: str
    f: float
    dof: int
    p_value: float

    def describe(self) -> str:
        """The warning's sentence naming the term and what to do."""
        return (
            f"the residuals follow {self.covariate} (likelihood-ratio F = {self.f:.3g} on "
            f"6 and {self.dof} dof, p = {self.p_value:.2g}): a {self.term} term is likely "
            f"missing, try --terms {self.term}"
        )


def candidate_covariates(
    design: Design, m: Measurements, frames: Frames | None, settings: TermSettings
) -> list[tuple[str, str, Array]]:
    """(term, description, Z (n, 6)) of every candidate the data allow."""
    n = len(m)
    cov = m.covariates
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
        step = np.diff(m.encoders, axis=0)
        d = np.where(np.vstack([step[:1], step]) >= 0, 1.0, -1.0)
        out.append(("backlash", "each leg's direction of motion from the previous row", d))
    mass = pose_masses(cov, settings, n)
    if mass is not None and np.any(mass > 0):
        p, R = base_poses(m, frames)
        f = leg_forces(design, p, R, mass, settings.load or Load(0.0))
        out.append(("compliance", "the leg forces of the load", f))
    return out


def term_tests(
    design: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    frames: Frames | None,
    basis: Array | None,
    settings: TermSettings,
    modelled: TermModel | None = None,
    coefficients: Array | None = None,
) -> list[TermTest]:
    """The F test of each candidate term at the fitted (design, frames) (module docstring).

    `basis`: the gauge basis U of the fit's unknowns (frames free), or None. `modelled`:
    the terms the fit has already, at `coefficients` (the others are the candidates).
    """
    if modelled is None:
        lin: Linearisation | TermLinearisation = linearise(design, m, model, noise, frames)
        k = 0
    else:
        c = np.zeros(modelled.size) if coefficients is None else coefficients
        lin = linearise_terms(design, c, m, model, noise, frames, modelled)
        k = modelled.size
    P = model + k + (0 if frames is None else N_FRAME)
    A = lin.whitened_jacobian.reshape(-1, P)
    if basis is not None:
        A = A @ basis
    # The leg offset and scale the model lacks join A: a residual that follows a leg's
    # displacement (a missing scale) is the per-leg trend test's to name, and the motion
    # direction along the rows correlates with the displacement.
    nuisance = [np.ones((len(m), N_LEGS))] if model == 36 else []
    nuisance += [m.encoders] if model < 48 else []
    if nuisance:
        A = np.concatenate([A, *(_whitened_legs(lin.cholesky, z) for z in nuisance)], axis=1)
    w = lin.whitened.reshape(-1)
    Q, _ = np.linalg.qr(A)
    w_perp = w - Q @ (Q.T @ w)
    S = float(w_perp @ w_perp)
    dof = w.size - A.shape[1] - N_LEGS
    out: list[TermTest] = []
    if dof <= 0 or S <= 0:
        return out
    done = () if modelled is None else modelled.terms
    for term, what, Z in candidate_covariates(design, m, frames, settings):
        if term in done:
            continue
        B = _whitened_legs(lin.cholesky, Z)
        B_perp = B - Q @ (Q.T @ B)
        if np.linalg.matrix_rank(B_perp) < N_LEGS:
            continue  # absorbed by the model's own parameters: nothing to test
        coef, *_ = np.linalg.lstsq(B_perp, w_perp, rcond=None)
        fitted = B_perp @ coef
        D = float(fitted @ fitted)
        F = (D / N_LEGS) / ((S - D) / dof)
        out.append(TermTest(term, what, F, dof, float(fdtrc(N_LEGS, dof, F))))
    return out


def _whitened_legs(cholesky: Array, Z: Array) -> Array:
    """(6n, 6) whitened columns of six per-leg coefficients with covariate Z (n, 6)."""
    n = Z.shape[0]
    J = np.zeros((n, N_LEGS, N_LEGS))
    for i in range(N_LEGS):
        J[:, i, i] = Z[:, i]
    out = np.asarray(np.linalg.solve(cholesky, J), dtype=np.float64).reshape(-1, N_LEGS)
    return out


def missing_terms(tests: list[TermTest], alpha: float = FALSE_ALARM) -> list[TermTest]:
    """The candidates significant at alpha / len(tests) (family-wise alpha), most first."""
    if not tests:
        return []
    level = alpha / len(tests)
    return sorted((t for t in tests if t.p_value < level), key=lambda t: t.p_value)
