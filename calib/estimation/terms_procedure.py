"""What `calib identify --terms ...` does: the identification with the non-geometric terms.

The same guards as calib.estimation.procedure (distinct poses, quaternion order, data
consistent with the nominal, the closed-form frames), then the covariates checked (each
term's column present and varying, else an error naming the column and what to measure),
the method on the extended model (calib.estimation.terms_gls: the pose observation model
extended by the terms, through the one core), and the honest-uncertainty step of every
observation model (calib.estimation.honest), with readings outside the stroke, repeated
rows and the unmodelled terms the residuals still follow.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.errors import CalibError
from calib.estimation.gls_large import LARGE
from calib.estimation.honest import honest_step
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.paper import check_distinct_poses
from calib.estimation.problem import Estimate, base_poses
from calib.estimation.procedure import (
    GUARD_SAMPLE,
    TERM_SAMPLE,
    PoseNoiseChoice,
)
from calib.estimation.registration import closed_form_frames
from calib.estimation.result import IdentificationResult, Status
from calib.estimation.terms_gls import (
    TermModel,
    estimate_noise_terms,
    identify_gls_terms,
    identify_robust_terms,
    pose_terms,
)
from calib.estimation.terms_large import identify_gls_terms_large
from calib.estimation.terms_model import TermEstimate
from calib.estimation.terms_paper import identify_paper_terms
from calib.mechanism.design import Design, Model, chain_size, check_model
from calib.mechanism.frames import check_frame
from calib.mechanism.terms import check_covariates, covariate_matrix
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import (
    check_consistent,
    check_quaternion_order,
    duplicate_warnings,
    exact_fit_warning,
    stroke_warnings,
)
from calib.observations.poses import Measurements
from calib.statistics.adequacy import adequacy_test
from calib.statistics.term_tests import TermTest, missing_terms, term_tests
from calib.warning_records import WarningCode, WarningRecord, records

TERM_METHODS = ("gls", "gls-robust", "paper")


def _missing(
    nominal: Design,
    result: IdentificationResult,
    m: Measurements,
    model: Model,
    noise: PoseNoise,
    tm: TermModel,
) -> list[TermTest]:
    """The terms not modelled that the residuals still follow (calib.statistics.term_tests),
    on the inliers (an even sample of TERM_SAMPLE rows, in their order)."""
    if result.terms is None:
        return []
    kept = m if not result.outliers else m.subset(np.setdiff1d(np.arange(len(m)), result.outliers))
    kept = kept.evenly_spaced(TERM_SAMPLE)
    obs = pose_terms(nominal, kept, model, noise, tm, result.frames is not None)
    at = TermEstimate(Estimate(result.design, result.frames), result.terms.vector())
    return missing_terms(term_tests(obs, at, kept.encoders, tm.settings))


def _check_term_choices(model: Model, frame: str, method: str) -> None:
    """The model, frame and a method that takes terms (CalibError naming the choices)."""
    check_model(model)
    check_frame(frame)
    if method not in TERM_METHODS:
        raise CalibError(f"method: {method!r} does not take --terms; use {', '.join(TERM_METHODS)}")
    if method == "paper" and frame == "tracker":
        raise CalibError(
            "method: the paper's method takes --terms in the base frame only; use gls or "
            "gls-robust with --frame tracker"
        )


def identify_with_terms(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    method: str,
    noise: PoseNoiseChoice,
    tm: TermModel,
    source: str = "measurements",
    frame: str = "base",
) -> IdentificationResult:
    """Guard the data and covariates, identify theta and the terms, report (module doc)."""
    _check_term_choices(model, frame, method)
    check_distinct_poses(measurements, chain_size(model) + len(tm.terms), source)
    sample = measurements.evenly_spaced(GUARD_SAMPLE)
    check_quaternion_order(nominal, sample, source)
    frames = None if frame == "base" else closed_form_frames(nominal, sample, source)
    check_consistent(nominal, measurements, source, frames)
    forces = None
    if "compliance" in tm.terms and (
        measurements.covariates is not None or tm.settings.load is not None
    ):
        p, R = base_poses(measurements, frames)
        forces = covariate_matrix(
            ("compliance",), measurements.covariates, tm.settings, nominal, p, R
        )[..., 0]
    check_covariates(tm.terms, measurements.covariates, tm.settings, source, forces)
    weights, notes = noise.noise, [noise.origin]
    if noise.estimate:
        found = estimate_noise_terms(nominal, measurements, model, frames, tm)
        weights, notes = found.noise, [found.describe()]
    if method == "gls" and len(measurements) >= LARGE:
        result = identify_gls_terms_large(nominal, measurements, model, weights, tm, frames)
    elif method == "gls":
        result = identify_gls_terms(nominal, measurements, model, weights, tm, frames)
    elif method == "gls-robust":
        result = identify_robust_terms(nominal, measurements, model, weights, tm, frames)
    else:
        result = identify_paper_terms(nominal, measurements, model, tm)
        # The paper's objective is unweighted: the adequacy test at its solution, weighted.
        coefficients = result.terms.vector() if result.terms else np.zeros(tm.size)
        at = TermEstimate(Estimate(result.design), coefficients)
        w = pose_terms(nominal, measurements, model, weights, tm, False).linearise(at).whitened
        unknowns = model + tm.size
        fit = adequacy_test(w, unknowns) if w.size > unknowns else None
        result = dataclasses.replace(result, adequacy=fit)
    if result.status != Status.CONVERGED:
        raise CalibError(
            f"{source}: identification with terms did not converge in {result.iterations} "
            "iterations; no result written"
        )
    warnings: list[WarningRecord] = list(
        records(WarningCode.STROKE, stroke_warnings(nominal, measurements.encoders))
    )
    warnings += records(WarningCode.DUPLICATE_ROWS, duplicate_warnings(measurements))
    warnings += result.warnings
    missing = _missing(nominal, result, measurements, model, weights, tm)
    warnings += records(WarningCode.MISSING_TERM, [t.describe() for t in missing])
    obs = pose_terms(nominal, measurements, model, weights, tm, frame == "tracker", source)
    coefficients = result.terms.vector() if result.terms else np.zeros(tm.size)
    result, more, warnings = honest_step(
        obs, TermEstimate(Estimate(result.design, result.frames), coefficients),
        dataclasses.replace(result, warnings=tuple(warnings)), method, frame, noise,
        ASSUMED_NOISE, tuple(t.term for t in missing),
        exact_fit_warning(len(measurements), model),
    )  # fmt: skip
    notes += more
    return dataclasses.replace(result, notes=tuple(notes) + result.notes, warnings=tuple(warnings))
