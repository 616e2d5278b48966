"""gls-robust with the non-geometric terms: GLS on the extended model with outlier poses
rejected as calib.estimation.robust rejects them (a pose's squared Mahalanobis residual
above the robust scale times the chi-square(6) quantile at the false-alarm rate over n).

Huber reweighting rounds first, so a blunder does not spread into the scale; then the
flagged poses (at most RobustOptions.max_outlier_fraction of them) are dropped and plain
GLS refits the kept ones. Large residuals everywhere reject nothing and say so.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.special import chdtri

from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import DOF, RobustOptions, rejection_threshold, robust_scale
from calib.estimation.terms_gls import TermModel, finish_terms, linearise_terms, solve_terms
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, chain_size
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode, WarningRecord


def _d2(
    design: Design,
    coeffs: np.ndarray,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    frames: Frames | None,
    tm: TermModel,
) -> np.ndarray:
    w = linearise_terms(design, coeffs, m, model, noise, frames, tm).whitened
    out: np.ndarray = np.sum(w**2, axis=1)
    return out


def identify_robust_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
    frames: Frames | None = None,
    options: SolverOptions | None = None,
    robust: RobustOptions | None = None,
) -> IdentificationResult:
    """Outlier-rejecting GLS of theta, the terms and the frames (module docstring)."""
    noise.require_weighting()
    opts, ropts = options or SolverOptions(), robust or RobustOptions()
    n = len(m)
    design, coeffs, found, status, trace = solve_terms(nominal, frames, m, model, noise, tm, opts)
    k0 = float(np.sqrt(chdtri(DOF, 1.0 - ropts.huber_quantile)))
    for _ in range(ropts.reweight_rounds):
        d = np.sqrt(_d2(design, coeffs, m, model, noise, found, tm))
        design, coeffs, found, status, more = solve_terms(
            nominal, frames, m, model, noise, tm, opts, k0 / np.maximum(d, k0)
        )
        trace += more
    unknowns = model + tm.size
    d2 = _d2(design, coeffs, m, model, noise, found, tm)
    scale = robust_scale(d2, unknowns)  # type: ignore[arg-type]
    threshold = rejection_threshold(n, ropts.false_alarm)
    flagged = np.flatnonzero(d2 > scale * threshold)
    note = (
        f"outlier threshold: Mahalanobis^2 > {scale:.3g} x {threshold:.4g} (false-alarm "
        f"probability {ropts.false_alarm} per data set)"
    )
    reason = None
    if scale > ropts.large_everywhere:
        reason = f"the residuals are {math.sqrt(scale):.3g}x the noise model on the median pose"
    elif flagged.size > ropts.max_outlier_fraction * n:
        reason = f"{flagged.size} of {n} poses stand out (outliers are few by definition)"
    if reason is not None or not flagged.size:
        result = finish_terms(
            nominal, design, coeffs, found, m, model, noise, tm, "gls-robust", status, trace
        )
        warnings: tuple[WarningRecord, ...] = ()
        if reason is not None:
            text = f"model error suspected, no pose rejected: {reason}"
            warnings = (WarningRecord(WarningCode.MODEL_ERROR, text),)
        return dataclasses.replace(result, notes=(*result.notes, note), warnings=warnings)
    inliers = np.setdiff1d(np.arange(n), flagged)
    kept = m.subset(inliers)
    check_distinct_poses(kept, chain_size(model) + len(tm.terms))
    design, coeffs, found, status, more = solve_terms(nominal, frames, kept, model, noise, tm, opts)
    result = finish_terms(
        nominal, design, coeffs, found, m, model, noise, tm, "gls-robust", status,
        trace + more, keep=inliers, outliers=tuple(int(i) for i in flagged),
    )  # fmt: skip
    rows = ", ".join(str(csv_line(int(i))) for i in flagged)
    notes = (note, f"rejected poses (their file lines): {rows}")
    return dataclasses.replace(result, notes=result.notes + notes)
