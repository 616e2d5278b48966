"""GLS with the non-geometric terms on many poses: normal equations chunk by chunk.

The extended problem of calib.estimation.terms_gls, with `A^T A` and `A^T w` of the
whitened Jacobian accumulated over chunks of poses (memory: the data plus one chunk):
calib.estimation.gls_large's chunked Gauss-Newton with the terms' per-leg columns, the
result assembled by the one core (calib.estimation.core.assemble). The fixed point is
the dense path's: the estimates agree to round-off.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.estimation.core import Assembly, Fit, assemble
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    frames_in_gauge,
    gauge_transforms,
)
from calib.estimation.gls_large import (
    CHUNK,
    check_normal_rank,
    chunk_normal_equations,
    chunked_gauss_newton,
    chunks,
    summed,
)
from calib.estimation.paper import SolverOptions
from calib.estimation.problem import N_FRAME, Estimate, residuals_and_covariance, update_frames
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import (
    TermModel,
    covariates_at,
    pose_terms,
    term_lengths,
    unknown_names,
)
from calib.estimation.terms_model import TermEstimate
from calib.mechanism.design import Design, Model
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_from_chi2

Array = NDArray[np.float64]


def _normal(
    design: Design,
    coeffs: Array,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    U: Array | None,
    chunk: int,
) -> tuple[Array, Array, float, float]:
    """N (p, p), g (p,), the cost and the residuals' sum of squares [m^2], over chunks
    of poses (calib.estimation.gls_large.chunk_normal_equations with the terms' columns)."""
    P = model + tm.size + (0 if frames is None else N_FRAME)

    def part(sub: Measurements) -> tuple[Array, Array, float, float]:
        Z = covariates_at(design, sub, frames, tm)
        return chunk_normal_equations(design, frames, sub, model, noise, Z, term_lengths(Z, coeffs))

    return summed(P, (part(m.subset(rows)) for rows in chunks(len(m), chunk)), U)


def _residuals(
    design: Design,
    coeffs: Array,
    frames: Frames | None,
    m: Measurements,
    noise: PoseNoise,
    tm: TermModel,
    chunk: int,
) -> Array:
    """The residuals (n, 6) [m] of the extended model, chunk by chunk."""
    out = np.empty((len(m), 6))
    for rows in chunks(len(m), chunk):
        sub = m.subset(rows)
        extra = term_lengths(covariates_at(design, sub, frames, tm), coeffs)
        out[rows] = residuals_and_covariance(design, sub, noise, frames, extra)[0]
    return out


def identify_gls_terms_large(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None = None,
    options: SolverOptions | None = None,
    chunk: int = CHUNK,
) -> IdentificationResult:
    """Chunked GLS of theta, the term coefficients and (from `frames`) the frames."""
    opts = options or SolverOptions()
    k = tm.size
    U = None if frames is None else allowed_directions(nominal, model, k + N_FRAME)
    names = unknown_names(model, tm, frames is not None)
    State = tuple[Design, Array, Frames | None]

    def normal(e: State) -> tuple[Array, Array, float, float]:
        return _normal(e[0], e[1], e[2], m, model, noise, tm, U, chunk)

    def update(e: State, step: Array) -> State:
        design = e[0].with_theta(e[0].to_theta(model) + step[:model])
        f = None if e[2] is None else update_frames(e[2], step[model + k :])
        return design, e[1] + step[model : model + k], f

    found = chunked_gauss_newton(
        normal, update, (nominal, np.zeros(k), frames), names, U, 6 * len(m), opts,
        "measurements (GLS with terms)",
    )  # fmt: skip
    design, coeffs, frames = found.estimate
    status, trace = found.status, found.trace
    N, _, cost, _ = found.normal
    if frames is not None:
        G, H = gauge_transforms(design, nominal)
        design, frames = design_in_gauge(design, G, H), frames_in_gauge(frames, G, H)
        N, _, cost, _ = normal((design, coeffs, frames))
    r = _residuals(design, coeffs, frames, m, noise, tm, chunk)
    s = check_normal_rank(N, names, "measurements", U)
    inv = np.asarray(np.linalg.inv(N), dtype=np.float64)
    cov = inv if U is None else U @ inv @ U.T
    dof = 6 * len(m) - N.shape[0]
    fit = adequacy_from_chi2(cost, dof) if dof > 0 else None
    obs = pose_terms(nominal, m, model, noise, tm, frames is not None)
    note = f"normal equations accumulated over {len(m)} poses in chunks of {chunk}"
    rms = float(np.sqrt(np.mean(r**2)))
    return assemble(
        obs, TermEstimate(Estimate(design, frames), coeffs),
        Fit("gls", status, tuple(trace), notes=(note,)), Assembly(cov, s, r, rms, fit),
    )  # fmt: skip
