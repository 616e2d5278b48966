"""Honest uncertainty of an identification, one step for every observation model: the
advice of a failed adequacy test (and the pose that stands out), the variance factor's
scaling of assumed noise (and what the rescaled std leave undetermined), the per-leg
trend warning of a model error."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.chain_gauge import base_points
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.nonlinearity import optimistic_std_warning
from calib.estimation.observation import ObservationModel
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import RobustOptions, standing_out_warning
from calib.mechanism.chains.interface import chain_index_table
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.design import Design
from calib.observations.plausibility import HasJoints, JointSet, far_joint_warnings
from calib.statistics.adequacy import Adequacy, too_small_warnings
from calib.statistics.rank import undetermined
from calib.warning_records import WarningCode, WarningRecord, records

E = TypeVar("E")
Array = NDArray[np.float64]
# The poses the leg trend test (and the standing-out line) use: an even sample of larger
# sets (its power at 2e4 poses is far beyond any need).
TREND_SAMPLE = 20000
ESTIMATED_NOTE = (
    "the adequacy test is no test here: the noise was estimated from these "
    "residuals (chi-square / dof = 1 by construction); the per-leg trend test checks "
    "the model instead"
)
# Point data with fewer than three targets: each pose's points do not give six leg errors.
UNCHECKED_NOTE = (
    "the adequacy test is no test here: the noise was estimated from these "
    "residuals (chi-square / dof = 1 by construction), and nothing checks the model "
    "instead (the per-leg trend test needs three targets off one line)"
)


def honest_step(
    obs: ObservationModel[E, Any],
    estimate: E,
    result: IdentificationResult[Any],
    method: str,
    frame: str,
    choice: NoiseChoice[Any],
    assumed_noise: object,
    terms: tuple[str, ...] = (),
    exact_fit: str | None = None,
) -> tuple[IdentificationResult[Any], list[str], list[WarningRecord]]:
    """The result (std scaled by the variance factor when the noise was assumed), the
    notes and the warnings (the result's first) of the honest-uncertainty step.

    `estimate` is the result's; `assumed_noise` the instrument's stand-in noise (a choice
    weighting by it states no level); `terms` the missing terms the residuals point to
    (named first in the advice); `exact_fit` the warning when no residual degree of
    freedom is left. Last, the joints that moved implausibly far and residuals far below
    a stated noise model."""
    warnings = list(result.warnings)
    notes: list[str] = []
    fit = result.adequacy
    if fit is not None and not fit.passed and not choice.estimate:
        text = adequacy_warning(fit, obs.model, method, frame, terms)
        warnings.append(WarningRecord(WarningCode.INADEQUATE, text))
        if method != "gls-robust" and len(obs) <= TREND_SAMPLE:
            line = standing_out_warning(obs, estimate)
            warnings += records(WarningCode.POSE_STANDS_OUT, [line])
    if fit is None:
        warnings += records(WarningCode.EXACT_FIT, [exact_fit])
    if fit is not None and choice.estimate:
        notes.append(ESTIMATED_NOTE if obs.trend_test() else UNCHECKED_NOTE)
    if fit is not None and choice.assumed and method != "paper":
        result = scale_by_variance_factor(result, fit.variance_factor)
        notes.append(variance_factor_note(fit.variance_factor))
        warnings += _undetermined_warnings(obs, result)
    if not any(w.code is WarningCode.MODEL_ERROR for w in warnings):
        warnings += _trend_warnings(obs, estimate, result)
    warnings += _optimistic_warnings(obs, estimate, result, method, choice, assumed_noise)
    far = far_joint_warnings(*_joint_sets(obs, result), _joint_std(obs, result.parameter_std))
    warnings += records(WarningCode.FAR_JOINTS, far)
    stated = not (choice.assumed or choice.estimate or choice.noise is assumed_noise)
    warnings += records(WarningCode.RESIDUALS_TOO_SMALL, too_small_warnings(fit, stated))
    return result, notes, warnings


def _optimistic_warnings(
    obs: ObservationModel[E, Any],
    estimate: E,
    result: IdentificationResult[Any],
    method: str,
    choice: NoiseChoice[Any],
    assumed_noise: object,
) -> tuple[WarningRecord, ...]:
    """The warning when the std are optimistic at the noise they state (second-order
    effects, calib.estimation.nonlinearity), on the inliers. A stand-in weighting states
    no noise level (noise-free data), and the paper's method no covariance to check."""
    fit = result.adequacy
    stand_in = choice.noise is assumed_noise and not (choice.assumed or choice.estimate)
    if method == "paper" or fit is None or stand_in:
        return ()
    factor = fit.variance_factor if choice.assumed else 1.0
    inliers = np.setdiff1d(np.arange(len(obs)), result.outliers)
    line = optimistic_std_warning(obs, estimate, inliers, factor)
    return records(WarningCode.STD_OPTIMISTIC, [line])


def _joint_sets(
    obs: ObservationModel[Any, Any], result: IdentificationResult[Any]
) -> tuple[HasJoints, HasJoints]:
    """The nominal's and the result's joint centres (UPS designs, or any chain kind's)."""
    if isinstance(obs.reference, Design) and isinstance(result.design, Design):
        return obs.reference, result.design
    if isinstance(obs.reference, Design):
        raise CalibError("far joints: a UPS nominal with a chain result")
    found = chains_of(result.design, obs.model)
    return (
        JointSet(obs.reference.platform_joints, base_points(obs.reference)),
        JointSet(found.platform_joints, base_points(found)),
    )


def _joint_std(obs: ObservationModel[Any, Any], std: Array) -> Array:
    """The std of a_i, b_i (36,) in the UPS layout (chain by chain: a_i, b_i), from theta's
    (every chain kind's block starts with a_i, b_i)."""
    if isinstance(obs.reference, Design):
        return std
    index = chain_index_table(obs.reference)[:, :6].reshape(-1)
    out: Array = std[index]
    return out


def _undetermined_warnings(
    obs: ObservationModel[Any, Any], result: IdentificationResult[Any]
) -> list[WarningRecord]:
    """A warning when, with the std rescaled to the residuals, some parameter direction
    is not determined (none otherwise)."""
    radius = float(np.mean(np.linalg.norm(obs.reference.platform_joints, axis=1)))
    weak = undetermined(result.covariance, obs.names[: obs.model], radius)
    if weak is None:
        return []
    # At the residuals' own scale the parameters are not determined: whether from
    # noise or from a blunder, the user must not read the numbers as a calibration.
    text = f"with the std rescaled to the residuals, the result is not determined: {weak}"
    text += " (an outlier or a model error? see the other warnings, try --method "
    text += "gls-robust, or give the real noise)"
    return [WarningRecord(WarningCode.UNDETERMINED, text)]


def _trend_warnings(
    obs: ObservationModel[E, Any], estimate: E, result: IdentificationResult[Any]
) -> list[WarningRecord]:
    """The "model error suspected" warning with the per-leg residual trends found on the
    inliers (an even sample of TREND_SAMPLE), if any."""
    rows = np.setdiff1d(np.arange(len(obs)), result.outliers)
    if rows.size > TREND_SAMPLE:
        rows = rows[np.linspace(0, rows.size - 1, TREND_SAMPLE).round().astype(np.intp)]
    kept = obs if rows.size == len(obs) else obs.subset(rows)
    trends = kept.trends(estimate, RobustOptions().trend_alpha)
    if not trends:
        return []
    return [WarningRecord(WarningCode.MODEL_ERROR, "model error suspected: " + "; ".join(trends))]


def scale_by_variance_factor(
    result: IdentificationResult[Any], factor: float
) -> IdentificationResult[Any]:
    """Every covariance and std of the result times the variance factor (std by its root)."""
    root = float(np.sqrt(factor))
    return dataclasses.replace(
        result,
        parameter_std=result.parameter_std * root,
        covariance=result.covariance * factor,
        frame_covariance=None
        if result.frame_covariance is None
        else result.frame_covariance * factor,
        target_std=None if result.target_std is None else result.target_std * root,
    )


def variance_factor_note(factor: float) -> str:
    """The note of a result whose std were scaled by the variance factor (assumed noise)."""
    return (
        f"parameter_std scaled by the a-posteriori variance factor {factor:.4g} (std x "
        f"{np.sqrt(factor):.3g}): the noise was assumed, not given"
    )


def adequacy_warning(
    fit: Adequacy, model: int, method: str, frame: str, terms: tuple[str, ...] = ()
) -> str:
    """The one-line warning of a failed adequacy test (pose or point data; the noise was
    stated or assumed, not estimated), suggesting only what was not tried; a missing
    term the residuals point to comes first."""
    tries = [f"--terms {t} (the residuals follow its covariate)" for t in terms]
    if method != "gls-robust":
        tries.append("--method gls-robust (outlier poses)")
    if model in (36, 42):
        tries.append("--model 48 (leg offsets and scales)")
    elif model == 54:
        tries.append("--model 60 (drive scales)")
    if frame != "tracker":
        tries.append("--frame tracker (the tracker measures in its own frame)")
    tries.append(
        "the real noise figures (--noise estimate only after the model fits: it "
        "absorbs model error into the noise)"
    )
    advice = "try " + ", ".join(tries)
    # chdtrc underflows to 0 below the smallest double: say so rather than "p = 0".
    p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
    return (
        f"the residuals are {fit.residual_factor:.3g}x larger than the noise model "
        f"(chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}); {advice}"
    )
