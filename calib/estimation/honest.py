"""Honest uncertainty of an identification: the variance factor's scaling of assumed
noise, and the advice of a failed adequacy test (pose and point data alike)."""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.estimation.result import IdentificationResult
from calib.mechanism.design import Model
from calib.statistics.adequacy import Adequacy


def scale_by_variance_factor(result: IdentificationResult, factor: float) -> IdentificationResult:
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
    fit: Adequacy, model: Model, method: str, frame: str, terms: tuple[str, ...] = ()
) -> str:
    """The one-line warning of a failed adequacy test (pose or point data; the noise was
    stated or assumed, not estimated), suggesting only what was not tried; a missing
    term the residuals point to comes first."""
    tries = [f"--terms {t} (the residuals follow its covariate)" for t in terms]
    if method != "gls-robust":
        tries.append("--method gls-robust (outlier poses)")
    if model != 48:
        tries.append("--model 48 (leg offsets and scales)")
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
