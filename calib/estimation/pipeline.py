"""The identification procedure of every instrument: what `calib identify` does, once.

The steps, in order: the instrument's guards (the model, frame and method it takes, its
data and covariates); the noise to weight by (the choice, or estimated from the
residuals); the instrument's checks with those weights; the fit by the method (a
one-line ConvergenceError naming the data when it does not converge); with
`--noise estimate` and outliers rejected, the noise estimated again on the poses kept
(the outliers inflated the first estimate) and the fit repeated; the adequacy test at a
solution that has none (the paper's unweighted method); the data's own warnings; the
unmodelled terms the residuals follow (calib.statistics.term_tests, through the
observation model's leg-length derivative); the honest-uncertainty step
(calib.estimation.honest); the instrument's last check of the result.

What differs between instruments is supplied by the instrument as a `Campaign`: pose
data (calib.estimation.procedure), pose data with terms
(calib.estimation.terms_procedure), point data with or without terms
(calib.estimation.point_procedure), point data of PUS and RSS machines
(calib.estimation.chain_point_procedure). The procedure never asks which one it has.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError
from calib.estimation.core import unconverged
from calib.estimation.honest import honest_step
from calib.estimation.noise_source import NoiseChoice, choice_kind
from calib.estimation.observation import ObservationModel
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_model import LegLengthModel, TermObservations
from calib.mechanism.terms import TermSettings
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.statistics.adequacy import Adequacy
from calib.statistics.term_tests import TermTest, missing_terms, term_tests
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]
N = TypeVar("N", PoseNoise, PointNoise)
# The poses the unmodelled-term tests use: 30000 residuals find a term far below the
# noise, and the stacked Jacobian they project on stays a few tens of MB.
TERM_SAMPLE = 5000
# An observation model the term tests take: one with an additive leg length, or one
# already extended by terms.
LegModel = LegLengthModel[Any, N] | TermObservations[Any, N]


class Campaign(Protocol[N]):
    """One instrument's campaign, for the one procedure (module docstring).

    Attributes: source (names the data in errors), encoders (n, 6) the readings in row
    order, settings (the reference temperature and load the term tests need),
    assumed_noise (the instrument's stand-in noise), exact_fit (the warning when no
    residual degree of freedom is left, or None), models_terms (whether the instrument
    can model the non-geometric terms: the unmodelled-term tests run only then).
    """

    @property
    def source(self) -> str: ...
    @property
    def encoders(self) -> Array: ...
    @property
    def settings(self) -> TermSettings: ...
    @property
    def assumed_noise(self) -> N: ...
    @property
    def exact_fit(self) -> str | None: ...
    @property
    def models_terms(self) -> bool: ...

    def guard(self, method: str) -> None:
        """CalibError when the choices or the data cannot be identified (before the noise)."""
        ...

    def estimated_noise(self, rows: NDArray[np.intp] | None) -> tuple[N, str]:
        """The noise estimated from the residuals of the poses `rows` (None: all), and
        the note that says so."""
        ...

    def check_weights(self, noise: N) -> None:
        """CalibError when, weighted by `noise`, the data cannot determine the model."""
        ...

    def fit(self, method: str, noise: N) -> IdentificationResult:
        """The method's result, converged or not (ConvergenceError may be raised)."""
        ...

    def convergence_hint(self, noise: N) -> str | None:
        """What a failed fit's error adds (the pose that stands out), or None."""
        ...

    def observations(self, noise: N) -> LegModel[N]:
        """The observation model of the data weighted by `noise`."""
        ...

    def estimate_of(self, result: IdentificationResult) -> Any:
        """The observation model's estimate at the result."""
        ...

    def adequacy_at(self, result: IdentificationResult, noise: N) -> Adequacy | None:
        """The adequacy test of the weighted residuals at a solution that has none."""
        ...

    def data_warnings(self) -> tuple[WarningRecord, ...]:
        """The data's own warnings (readings outside the stroke, repeated rows)."""
        ...

    def finish(self, result: IdentificationResult, noise: N) -> IdentificationResult:
        """The result after the instrument's last check (CalibError) and fields."""
        ...


def identify_campaign(
    campaign: Campaign[N], method: str, choice: NoiseChoice[N]
) -> IdentificationResult:
    """Guard, weight, fit and report honestly (module docstring)."""
    campaign.guard(method)
    weights: N = choice.noise
    notes: list[str] = [choice.origin]
    if choice.estimate:
        weights, note = campaign.estimated_noise(None)
        notes = [note]
    campaign.check_weights(weights)
    result: IdentificationResult = _fitted(campaign, method, weights)
    if choice.estimate and result.outliers:
        kept = np.setdiff1d(np.arange(len(campaign.encoders)), result.outliers)
        weights, note = campaign.estimated_noise(kept)
        notes = [note + " (on the poses kept)"]
        result = _fitted(campaign, method, weights)
    if result.adequacy is None:
        result = dataclasses.replace(result, adequacy=campaign.adequacy_at(result, weights))
    obs = campaign.observations(weights)
    estimate = campaign.estimate_of(result)
    missing = _missing_terms(campaign, obs, estimate, result) if campaign.models_terms else []
    warnings = [*campaign.data_warnings(), *result.warnings]
    warnings += records(WarningCode.MISSING_TERM, [t.describe() for t in missing])
    model: ObservationModel[Any, N] = obs
    honest = honest_step(
        model, estimate, dataclasses.replace(result, warnings=tuple(warnings)), method,
        "tracker" if obs.frame_columns() is not None else "base", choice,
        campaign.assumed_noise, tuple(t.term for t in missing), campaign.exact_fit,
    )  # fmt: skip
    result, warnings = honest[0], honest[2]
    more: list[str] = honest[1]
    result = campaign.finish(result, weights)
    # The paper's method is unweighted: its own notes, not the noise it was not weighted by.
    own: tuple[str, ...] = () if method == "paper" else (*notes, *more)
    return dataclasses.replace(
        result,
        notes=(*own, *result.notes),
        warnings=tuple(warnings),
        noise_origin=choice_kind(choice),
    )


def _fitted(campaign: Campaign[N], method: str, noise: N) -> IdentificationResult:
    """The converged fit, or ConvergenceError naming the data (and the campaign's hint)."""
    try:
        result = campaign.fit(method, noise)
        why = unconverged(result)
        if why is None:
            return result
    except ConvergenceError as exc:
        why = str(exc)
    hint = campaign.convergence_hint(noise)
    raise ConvergenceError(
        f"{campaign.source}: {why}; no result written" + (f"; {hint}" if hint else "")
    ) from None


def _missing_terms(
    campaign: Campaign[N], obs: LegModel[N], estimate: Any, result: IdentificationResult
) -> list[TermTest]:
    """The unmodelled terms the residuals point to, tested on the inliers (an even
    sample of TERM_SAMPLE rows, in their order)."""
    rows = np.setdiff1d(np.arange(len(obs)), result.outliers)
    if rows.size > TERM_SAMPLE:
        rows = rows[np.linspace(0, rows.size - 1, TERM_SAMPLE).round().astype(np.intp)]
    kept = obs if rows.size == len(obs) else obs.subset(rows)
    encoders = campaign.encoders[rows]
    return missing_terms(term_tests(kept, estimate, encoders, campaign.settings))
