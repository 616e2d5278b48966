"""GLS with the non-geometric terms (calib.mechanism.terms) on top of the 36/42/48 model.

Unknowns x = [theta (model), term coefficients (6 per term: thermal, backlash,
compliance), frames (12, tracker frame)]. The residual gains `sum_t c_ti z_tij` and the
Jacobian the columns `dr_ij / dc_ti = z_tij` (leg i's own row only, so the chains still
decouple). The compliance covariate, the leg force f_ij, is recomputed with the current
geometry at every linearisation; its Jacobian column holds f at that geometry (the
neglected part, `c_i df_ij/dtheta`, is of relative size c f / L, ~1e-5 for 10 um of
deflection on a 1 m leg): the iteration's fixed point is still the exact least-squares
solution, since the residuals are evaluated exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, ConvergenceError
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
)
from calib.estimation.gls import gauss_newton_step, weighted_system
from calib.estimation.paper import SolverOptions
from calib.estimation.problem import N_FRAME, base_poses, linearise, update_frames
from calib.estimation.registration import FRAME_PARAMETER_NAMES
from calib.estimation.result import IdentificationResult, IterationRecord, Status
from calib.mechanism.design import N_LEGS, Design, Model, parameter_names
from calib.mechanism.frames import Frames
from calib.mechanism.terms import (
    TermCoefficients,
    TermSettings,
    covariate_matrix,
    term_parameter_names,
)
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_test
from calib.statistics.rank import check_rank, gauge_fixed_covariance

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TermModel:
    """The terms to identify and the settings their covariates need."""

    terms: tuple[str, ...]
    settings: TermSettings = field(default_factory=TermSettings)

    @property
    def size(self) -> int:
        """Coefficients: 6 per term."""
        return N_LEGS * len(self.terms)


@dataclass(frozen=True, eq=False)
class TermLinearisation:
    """The extended problem at one estimate: residuals r (n, 6) [m], their Cholesky factors
    (n, 6, 6), whitened residuals (n, 6), whitened Jacobian (n, 6, P) and covariates Z
    (n, 6, terms)."""

    residuals: Array
    cholesky: Array
    whitened: Array
    whitened_jacobian: Array
    covariates: Array


def term_lengths(Z: Array, coefficients: Array) -> Array:
    """The leg length the terms add (n, 6) [m]: sum_t c_ti Z_ti."""
    c = coefficients.reshape(Z.shape[2], N_LEGS)
    out: Array = np.einsum("nit,ti->ni", Z, c)
    return out


def covariates_at(design: Design, m: Measurements, frames: Frames | None, tm: TermModel) -> Array:
    """Z (n, 6, terms) at the poses the measurements imply with this geometry and frames."""
    p, R = base_poses(m, frames)
    return covariate_matrix(tm.terms, m.covariates, tm.settings, design, p, R)


def term_jacobian(Z: Array) -> Array:
    """dr/dc (n, 6, 6 * terms): column 6t + i holds Z[:, i, t] on leg i's row."""
    n, _, nt = Z.shape
    J = np.zeros((n, N_LEGS, N_LEGS * nt))
    for t in range(nt):
        for i in range(N_LEGS):
            J[:, i, N_LEGS * t + i] = Z[:, i, t]
    return J


def linearise_terms(
    design: Design,
    coefficients: Array,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    frames: Frames | None,
    tm: TermModel,
) -> TermLinearisation:
    """Residuals and whitened Jacobian of the extended model (module docstring)."""
    Z = covariates_at(design, m, frames, tm)
    lin = linearise(design, m, model, noise, frames, term_lengths(Z, coefficients))
    Wt = np.asarray(np.linalg.solve(lin.cholesky, term_jacobian(Z)), dtype=np.float64)
    W = np.concatenate(
        [lin.whitened_jacobian[..., :model], Wt, lin.whitened_jacobian[..., model:]], axis=-1
    )
    return TermLinearisation(lin.residuals, lin.cholesky, lin.whitened, W, Z)


def unknown_names(model: Model, tm: TermModel, frames: bool) -> tuple[str, ...]:
    """theta's names, the coefficients', then the frame increments'."""
    return (
        parameter_names(model)
        + term_parameter_names(tm.terms)
        + (FRAME_PARAMETER_NAMES if frames else ())
    )


# Step halvings before giving up: 2^-30 of a Gauss-Newton step is round-off.
_MAX_HALVINGS = 30


def _apply(
    design: Design, coeffs: Array, frames: Frames | None, step: Array, model: Model, k: int
) -> tuple[Design, Array, Frames | None]:
    trial = design.with_theta(design.to_theta(model) + step[:model])
    c = coeffs + step[model : model + k]
    f = None if frames is None else update_frames(frames, step[model + k :])
    return trial, c, f


def solve_terms(
    nominal: Design,
    start_frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    options: SolverOptions,
    weights: Array | None = None,
) -> tuple[Design, Array, Frames | None, Status, tuple[IterationRecord, ...]]:
    """Gauss-Newton on the extended model from the nominal, zero coefficients and the
    registered frames; steps in the gauge of `nominal` (frames free), optional per-pose
    weights (n,); a step is halved while it raises the cost."""
    k = tm.size
    frames = start_frames
    P = model + k + (0 if frames is None else N_FRAME)
    U = None if frames is None else allowed_directions(nominal, model, k + N_FRAME)
    names = unknown_names(model, tm, frames is not None)
    rows = None if weights is None else np.repeat(np.sqrt(weights), N_LEGS)
    design, coeffs = nominal, np.zeros(k)
    lin = linearise_terms(design, coeffs, m, model, noise, frames, tm)
    trace: list[IterationRecord] = []
    status, previous = Status.MAX_ITERATIONS, np.inf
    for it in range(1, options.max_iter + 1):
        w, A = weighted_system(lin, U, P, rows)
        if it == 1:
            check_rank(A, names, "measurements (GLS with terms)", U)
        step, step_norm = gauss_newton_step(w, A, U)
        if not np.isfinite(step_norm):
            raise ConvergenceError(f"identification diverged at iteration {it}")
        cost = float(w @ w)
        rms = float(np.sqrt(np.mean(lin.residuals**2)))
        trace.append(IterationRecord(it, rms, step_norm, cost))
        t = 1.0
        for _ in range(_MAX_HALVINGS):
            try:
                trial = _apply(design, coeffs, frames, t * step, model, k)
                new = linearise_terms(*trial[:2], m, model, noise, trial[2], tm)
                r = np.linalg.solve(lin.cholesky, new.residuals[..., None])[..., 0].reshape(-1)
                new_cost = float(np.sum((r if rows is None else r * rows) ** 2))
            except CalibError:
                new_cost = np.inf
            small = t * step_norm <= options.xtol
            if np.isfinite(new_cost) and (new_cost <= cost * (1.0 + 1e-9) or small):
                break
            t *= 0.5
        else:
            raise ConvergenceError(
                f"identification diverged at iteration {it}: no fraction of the step reduces "
                "the residuals; the data do not fit the nominal design and terms"
            )
        design, coeffs, frames = trial
        lin = new
        if options.stop(step_norm, previous):
            status = Status.CONVERGED
            break
        previous = step_norm
    if frames is not None:
        G, H = gauge_transforms(design, nominal)
        design, frames = design_in_gauge(design, G, H), frames_in_gauge(frames, G, H)
    return design, coeffs, frames, status, tuple(trace)


def finish_terms(
    nominal: Design,
    design: Design,
    coeffs: Array,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    method: str,
    status: Status,
    trace: tuple[IterationRecord, ...],
    keep: NDArray[np.intp] | None = None,
    outliers: tuple[int, ...] = (),
) -> IdentificationResult:
    """The result: inverse Fisher information of theta, the coefficients and the frames
    (gauge-fixed with frames); parameter_std covers theta then the terms, `covariance`
    is theta's block (the geometry's, as without terms)."""
    k = tm.size
    lin = linearise_terms(design, coeffs, m, model, noise, frames, tm)
    rows = np.arange(len(m)) if keep is None else keep
    P = model + k + (0 if frames is None else N_FRAME)
    U = None if frames is None else allowed_directions(nominal, model, k + N_FRAME)
    A = lin.whitened_jacobian[rows].reshape(-1, P)
    names = unknown_names(model, tm, frames is not None)
    cov, s = gauge_fixed_covariance(A, names, "measurements", U)
    unknowns = P if U is None else U.shape[1]
    dof = lin.whitened[rows].size - unknowns
    fit = adequacy_test(lin.whitened[rows], unknowns) if dof > 0 else None
    g = model + k
    return IdentificationResult(
        design=design,
        model=model,
        method=method,
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(lin.residuals[rows] ** 2))),
        parameter_std=np.sqrt(np.diag(cov[:g, :g])),
        covariance=cov[:model, :model],  # of theta, as every consumer of a result takes it
        condition_number=float(s.max() / s.min()),
        residuals=lin.residuals,
        trace=trace,
        outliers=outliers,
        notes=(
            f"weighted by {noise.describe()}",
            "model adequacy: no residual degrees of freedom" if fit is None else fit.describe(),
            f"terms modelled: {', '.join(tm.terms)}",
        ),
        frames=frames,
        frame_covariance=None if frames is None else cov[g:, g:],
        adequacy=fit,
        noise=noise,
        terms=TermCoefficients.from_vector(tm.terms, coeffs),
        term_settings=tm.settings,
    )


def identify_gls_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None = None,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """GLS of theta, the term coefficients and (from the registered `frames`) the frames."""
    noise.require_weighting()
    opts = options or SolverOptions()
    design, coeffs, found, status, trace = solve_terms(nominal, frames, m, model, noise, tm, opts)
    return finish_terms(nominal, design, coeffs, found, m, model, noise, tm, "gls", status, trace)


def term_bound(
    truth: Design,
    coefficients: Array,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None,
    nominal: Design,
) -> Array:
    """The Cramer-Rao bound (P, P) of theta, the coefficients and (gauge-fixed) the frames
    at the truth, for the noise-free measurements `m` of a campaign [SI^2]."""
    lin = linearise_terms(truth, coefficients, m, model, noise, frames, tm)
    P = model + tm.size + (0 if frames is None else N_FRAME)
    U = None if frames is None else allowed_directions(nominal, model, tm.size + N_FRAME)
    names = unknown_names(model, tm, frames is not None)
    cov, _ = gauge_fixed_covariance(lin.whitened_jacobian.reshape(-1, P), names, "bound", U)
    return cov
