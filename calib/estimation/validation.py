"""Held-out validation of a geometry on a measurement campaign (`python -m calib validate`).

For each geometry (the nominal before calibration, the result after) and the same
measurements, none of which the identification saw:

- in the tracker's frame the campaign's frames are registered to that geometry first
  (the instrument's closed-form start, then the one core's registration on the frame
  columns; the tracker may have moved since the calibration campaign);
- the residuals at the registered estimate and what the instrument adds to them
  (calib.estimation.held_out: for poses the leg residuals `L0 + s q - |l|` [m] and the
  forward-kinematics pose errors along and about X, Y, Z of the base frame [m, rad]; for
  points the point residuals per target).

One flow (evaluate) for every instrument: the observation model supplies its start, its
guards and its record (HeldOutModel).

And whether the held-out data fit (fit_warnings): the "after" geometry worse than the
"before" (the geometry does not describe this machine), the whitened residuals' chi-square
against the stated noise (nd less the registered frame's unknowns;
the geometry's own uncertainty allowed for: GeometryShare, computed on these poses from
the result's std), and the line of the largest residual when one pose stands out from
the others (the rule of calib.estimation.robust, with the same allowance per pose).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from calib.errors import ConvergenceError
from calib.estimation.core import register
from calib.estimation.geometry_share import EXACT, GeometryShare, geometry_share
from calib.estimation.held_out import HeldOut
from calib.estimation.observation import Linearised, ObservationModel
from calib.estimation.paper import SolverOptions
from calib.estimation.result import Status
from calib.files.result_check import check_result
from calib.files.textfile import csv_line
from calib.statistics.adequacy import Adequacy, adequacy_from_chi2, too_small_warnings
from calib.warning_records import WarningCode, WarningRecord, records

Array = NDArray[np.float64]
E = TypeVar("E")
H = TypeVar("H", bound=HeldOut, covariant=True)


class HeldOutModel(ObservationModel[E, Any], Protocol[E, H]):
    """An observation model that judges a fixed geometry on held-out data (evaluate).

    held_out_start: the reference geometry (the one judged) with, in the tracker frame,
    the instrument's frame found in closed form from these data (its guards passed);
    check_held_out: the guards at the registered estimate (data in another unit or frame);
    held_out: the instrument's record of the residuals there, its own figures added.
    """

    def held_out_start(self) -> E: ...
    def check_held_out(self, estimate: E, lin: Linearised) -> None: ...
    def held_out(
        self, estimate: E, lin: Linearised, iterations: int, share: GeometryShare
    ) -> H: ...


def evaluate(
    obs: HeldOutModel[E, H], variances: tuple[int, Array, Array | None] | None = None
) -> H:
    """The residuals of the geometry `obs.reference` on its campaign (module docstring),
    the instrument's frame registered to it first when the data are in the tracker's
    frame (the one core's registration); `variances` (geometry_variances): the
    geometry's own uncertainty (None: exact)."""
    start = obs.held_out_start()
    if obs.frame_columns() is None:
        at, lin, steps, converged = start, obs.linearise(start), 0, True
    else:
        found = register(obs, start, SolverOptions())
        at, lin, steps = found.estimate, found.lin, len(found.trace)
        converged = found.status == Status.CONVERGED
    # Before a failed registration's message: data in another unit or frame are its cause.
    obs.check_held_out(at, lin)
    if not converged:
        raise ConvergenceError(
            f"{obs.source}: registering the frames to the geometry did not converge in "
            f"{steps} steps"
        )
    share = EXACT if variances is None else campaign_share(obs, at, variances)
    return obs.held_out(at, lin, steps, share)


# "after" worse than "before" by more than this factor (leg residual RMS) is not noise.
WORSE_FACTOR = 1.1
_FALSE_ALARM = 0.01  # per data set, as calib.estimation.robust
_MAX_STANDING_OUT = 0.25
_LARGE_EVERYWHERE = 4.0  # robust variance scale: as calib.estimation.robust.RobustOptions
_FAR_OUT = 10.0  # then only a pose 10x the median pose's Mahalanobis residual is named


def geometry_variances(
    data: object, source: str = "result"
) -> tuple[int, Array, Array | None] | None:
    """The result's (model, theta variances (model,), target variances (3k,) or None), from
    its `parameter_std` and `target_std`; None for a nominal (no `parameter_std`: taken as
    exact). A re-registered result (calib register) keeps its geometry's std, so it needs
    nothing carried over.

    The result JSON stores the std, not the covariance: the geometry's covariance is taken
    as diag(std^2), an approximation that leaves out the correlations. An unknown std
    (null: no residual degrees of freedom) counts as 0. A malformed result field raises
    InputError naming `source` (calib.files.result_check.check_result: the std, squared here,
    within range).
    """
    if not isinstance(data, dict):
        return None
    check_result(data, source)
    std, model = data.get("parameter_std"), data.get("model")
    if std is None or model is None:
        return None
    # The terms' std follow theta's (DESIGN.md); the allowance covers the geometry's.
    var = np.array([0.0 if v is None else v for v in std], dtype=float)[: int(model)] ** 2
    return int(model), var, target_variances(data)


def target_variances(data: dict[str, Any]) -> Array | None:
    """The target variances (3k,) [m^2] of a result's `target_std` (null: 0), or None."""
    targets = data.get("target_std")
    if not targets:
        return None
    t = np.array([[0.0 if v is None else v for v in row] for row in targets], dtype=float)
    out: Array = t.reshape(-1) ** 2
    return out


def campaign_share(
    obs: ObservationModel[E, Any], estimate: E, variances: tuple[int, Array, Array | None]
) -> GeometryShare:
    """GeometryShare of any campaign at `estimate`: the geometry's columns are theta's and,
    when the result has their std (target variances), the unknowns after the frame's;
    the frame columns (calib.estimation.observation) are what the registration fits."""
    model, var, tvar = variances
    W = obs.linearise(estimate).whitened_jacobian
    frame = obs.frame_columns()
    rest = model if frame is None else frame.stop
    columns, values = [W[..., :model]], [var]
    if tvar is not None and tvar.size == W.shape[-1] - rest:
        columns.append(W[..., rest:])
        values.append(tvar)
    return geometry_share(
        np.concatenate(columns, axis=-1),
        np.concatenate(values),
        None if frame is None else W[..., frame],
    )


def holdout_adequacy(
    whitened: Array, frame_unknowns: int, share: GeometryShare = EXACT
) -> Adequacy | None:
    """The chi-square test of the whitened residuals (n, d) on nd - unknowns dof, the
    geometry's share allowed for (GeometryShare: chi2(dof) + sum lambda_i chi2(1)), by
    Satterthwaite's scaled chi-square of the same mean and variance: g chi2(h), g = var /
    (2 mean), h = 2 mean^2 / var. The Adequacy then has h (rounded) dof and the variance
    factor chi2 / mean; an exact geometry: the plain test on nd - unknowns."""
    dof = int(whitened.size) - frame_unknowns
    if dof <= 0 or not np.all(np.isfinite(whitened)):
        return None
    chi2 = float(np.sum(whitened**2))
    lam = share.eigenvalues
    if lam.size == 0:
        return adequacy_from_chi2(chi2, dof)
    mean = dof + float(lam.sum())
    var = 2.0 * dof + 2.0 * float(np.sum(lam**2))
    h = max(1, round(2.0 * mean**2 / var))
    return adequacy_from_chi2(chi2 / mean * h, h)


def standing_out_poses(
    whitened: Array, frame_unknowns: int, share: GeometryShare | None = None
) -> tuple[NDArray[np.intp], Array, float]:
    """The poses whose Mahalanobis residual d2 stands out (robust median scale, chi-square(d)
    quantile at 1 % / n; none when too many do or the median pose's is large: a model
    error), d2 (n,) and the scale. d2 is taken in I + share.per_pose[j] (the geometry's
    own uncertainty), so a pose the geometry predicts poorly is not a blunder."""
    (n, d), none = whitened.shape, np.zeros(0, dtype=np.intp)
    if share is not None and share.per_pose is not None and share.per_pose.shape[0] == n:
        inflated = np.eye(d) + share.per_pose
        d2 = np.einsum("ni,ni->n", whitened, np.linalg.solve(inflated, whitened[..., None])[..., 0])
    else:
        d2 = np.sum(whitened**2, axis=1)
    if n < 3:
        return none, d2, 1.0
    expected = float(chdtri(d, 0.5)) * max(d - frame_unknowns / n, 1.0) / d
    scale = max(1.0, float(np.median(d2)) / expected)
    flagged = np.flatnonzero(d2 > scale * float(chdtri(d, _FALSE_ALARM / n)))
    # Large everywhere: a model error, unless one pose is far beyond even that (a blunder
    # the registered frames spread over every pose: registration is not robust).
    if (flagged.size == 0 or flagged.size > _MAX_STANDING_OUT * n) or (
        scale > _LARGE_EVERYWHERE and d2[flagged].max() < _FAR_OUT**2 * np.median(d2)
    ):
        return none, d2, scale
    return flagged, d2, scale


def standing_out_line(
    whitened: Array,
    residuals: Array,
    frame_unknowns: int,
    label: Callable[[int], str],
    what: str = "held-out residual",
    share: GeometryShare | None = None,
) -> str | None:
    """The line of the worst pose of standing_out_poses (`share` likewise), naming its
    largest residual's column by `label`; None when none stands out."""
    (flagged, d2, scale), d = standing_out_poses(whitened, frame_unknowns, share), whitened.shape[1]
    if flagged.size == 0:
        return None
    worst = int(flagged[np.argmax(d2[flagged])])
    col = int(np.argmax(np.abs(residuals[worst])))
    return (
        f"the largest {what} is at line {csv_line(worst)} ({label(col)}: "
        f"{residuals[worst, col] * 1e3:.4g} mm; {math.sqrt(d2[worst] / (scale * d)):.3g}x "
        f"the median pose's, {flagged.size} pose(s) stand out): a blunder in that row?"
    )


def fit_warnings(
    before_rms: float | None,
    after_rms: float,
    fit: Adequacy | None,
    standing_out: str | None,
    what: str = "leg",
    allowance: float = 1.0,
) -> list[WarningRecord]:
    """The validation's warnings (module docstring); `fit` None: the noise is not known."""
    out = []
    # Worse but within the noise (a nominal already exact, the result's own std): silent.
    within_noise = fit is not None and fit.passed
    # Without stated noise nothing says how much of "after" is the result's own scatter (an
    # exact nominal and a result within its std: 0.022 mm after, 0.017 before): only an
    # "after" beyond what that scatter allows warns, by a factor 2 or 1.5 sqrt(allowance)
    # (the RMS grows as the square root of the chi-square's allowance), whichever is larger.
    factor = WORSE_FACTOR if fit is not None else max(2.0, 1.5 * math.sqrt(allowance))
    if before_rms is not None and after_rms > factor * before_rms and not within_noise:
        text = (
            f"the result fits these held-out poses worse than the nominal ({what} residual "
            f"RMS {after_rms * 1e3:.4g} mm after, {before_rms * 1e3:.4g} mm before): the "
            "geometry does not describe this machine (a wrong file, another machine's "
            "result, or a changed leg order?)"
        )
        out.append(WarningRecord(WarningCode.WORSE_THAN_NOMINAL, text))
    if fit is not None and not fit.passed:
        p_text = f"{fit.p_value:.2g}" if fit.p_value > 0 else "< 1e-300"
        text = (
            f"the held-out {what} residuals are {fit.residual_factor:.3g}x the noise model "
            f"after calibration (chi-square {fit.chi2:.4g} on {fit.dof} dof, p = {p_text}): "
            "the result does not predict these poses (an error outside the model, the "
            "machine changed, a blunder, or noise figures too small)"
        )
        out.append(WarningRecord(WarningCode.INADEQUATE, text))
    return out + list(records(WarningCode.POSE_STANDS_OUT, [standing_out]))


def validate_warnings(
    before: HeldOut | None, after: HeldOut, frame: str, stated: bool
) -> tuple[Adequacy | None, list[WarningRecord]]:
    """The adequacy of `after` (None without stated noise) and the warnings (with
    residuals far below a stated noise model: calib.statistics.adequacy.too_small_warnings),
    the geometry's own uncertainty allowed for by after.share."""
    share = after.share or EXACT
    unknowns = after.frame_unknowns(frame)
    fit = holdout_adequacy(after.whitened, unknowns, share) if stated else None
    line = standing_out_line(after.whitened, after.residuals, unknowns, after.label, share=share)
    before_rms = None if before is None else before.rms
    warnings = fit_warnings(
        before_rms, after.rms, fit, line, what=after.what, allowance=share.allowance
    )
    return fit, warnings + list(
        records(WarningCode.RESIDUALS_TOO_SMALL, too_small_warnings(fit, stated))
    )
