"""What `calib identify --terms ...` does: the identification with the non-geometric terms,
pose data's campaign of the one procedure (calib.estimation.pipeline) with the terms.

The same guards as calib.estimation.procedure (distinct poses, quaternion order, data
consistent with the nominal, the closed-form frames), then the covariates checked (each
term's column present and varying, else an error naming the column and what to measure),
the method on the extended model (calib.estimation.terms_gls: the pose observation model
extended by the terms, through the one core); the procedure's steps after the fit are
those of every observation model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.gls_large import LARGE
from calib.estimation.pipeline import LegModel, identify_campaign
from calib.estimation.problem import Estimate, base_poses
from calib.estimation.procedure import PoseCampaign, PoseNoiseChoice
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import (
    TermModel,
    estimate_noise_terms,
    identify_gls_terms,
    identify_robust_terms,
    pose_terms,
)
from calib.estimation.terms_large import identify_gls_terms_large
from calib.estimation.terms_model import TermEstimate, TermObservations
from calib.estimation.terms_paper import identify_paper_terms
from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import check_frame
from calib.mechanism.terms import check_covariates, covariate_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.adequacy import Adequacy, adequacy_test

TERM_METHODS = ("gls", "gls-robust", "paper")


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
    campaign = TermPoseCampaign(nominal, measurements, model, source, frame, tm.settings, tm=tm)
    return identify_campaign(campaign, method, noise)


@dataclass(frozen=True, eq=False)
class TermPoseCampaign(PoseCampaign):
    """Pose data with the terms `tm`, for the one procedure: the pose guards and the
    covariates' (calib.mechanism.terms.check_covariates), the methods of TERM_METHODS."""

    tm: TermModel = field(kw_only=True)

    def guard(self, method: str) -> None:
        m, source, tm = self.measurements, self.source, self.tm
        _check_term_choices(self.model, self.frame, method)
        self.check_data(len(tm.terms))
        forces = None
        if "compliance" in tm.terms and (m.covariates is not None or tm.settings.load is not None):
            p, R = base_poses(m, self.frames)
            forces = covariate_matrix(
                ("compliance",), m.covariates, tm.settings, self.nominal, p, R
            )[..., 0]
        check_covariates(tm.terms, m.covariates, tm.settings, source, forces)

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[PoseNoise, str]:
        m = self.measurements if rows is None else self.measurements.subset(rows)
        found = estimate_noise_terms(self.nominal, m, self.model, self.frames, self.tm)
        return found.noise, found.describe()

    def check_weights(self, noise: PoseNoise) -> None:
        """The covariates' checks (guard) and the distinct poses stand for the rank here."""

    def fit(self, method: str, noise: PoseNoise) -> IdentificationResult:
        args = (self.nominal, self.measurements, self.model, noise, self.tm, self.frames)
        if method == "gls" and len(self.measurements) >= LARGE:
            return identify_gls_terms_large(*args)
        if method == "gls":
            return identify_gls_terms(*args)
        if method == "gls-robust":
            return identify_robust_terms(*args)
        return identify_paper_terms(self.nominal, self.measurements, self.model, self.tm)

    def observations(self, noise: PoseNoise) -> LegModel[PoseNoise]:
        return self._terms(noise)

    def _terms(self, noise: PoseNoise) -> TermObservations[Estimate, PoseNoise]:
        m, tracker = self.measurements, self.frame == "tracker"
        return pose_terms(self.nominal, m, self.model, noise, self.tm, tracker, self.source)

    def estimate_of(self, result: IdentificationResult) -> Estimate | TermEstimate[Estimate]:
        coefficients = result.terms.vector() if result.terms else np.zeros(self.tm.size)
        return TermEstimate(Estimate(result.design, result.frames), coefficients)

    def adequacy_at(self, result: IdentificationResult, noise: PoseNoise) -> Adequacy | None:
        """The paper's objective is unweighted: the adequacy test at its solution, weighted."""
        coefficients = result.terms.vector() if result.terms else np.zeros(self.tm.size)
        at = TermEstimate(Estimate(result.design, result.frames), coefficients)
        w = self._terms(noise).linearise(at).whitened
        unknowns = self.model + self.tm.size
        return adequacy_test(w, unknowns) if w.size > unknowns else None
