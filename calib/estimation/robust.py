"""Robust GLS: reject poses that stand out from the others, never hide a model error.

For any observation model (calib.estimation.observation: pose or point data alike), with
d residuals per pose (6 for a pose, 3 per target for points), each pose's squared
Mahalanobis residual `d_j^2 = r_j^T C_j^-1 r_j` is about chi-square with d (fewer after
the fit: d - p/n on average, p the identifiable unknowns) degrees of freedom.

1. GLS on all poses (in the base or the tracker frame);
2. the robust scale: the median d^2 over its expected median, at least 1. A pose is an
   outlier only when it stands out from the *other* poses, `d_j^2 > scale * t` with `t`
   the chi-square(d) quantile at `false_alarm / n` (Bonferroni: a clean data set loses
   a pose with probability <= false_alarm). Huber-reweighted GLS with the same scale
   bounds the outliers' pull before they are judged;
3. model error, not outliers, when the scale itself is large (the residuals are large
   everywhere: `large_everywhere`), when more than `max_outlier_fraction` of the poses
   stand out, or when a leg's residuals follow its displacement or carry an offset
   (calib.statistics.leg_trends, on the poses kept): then nothing is rejected, the result is the GLS
   of
   all poses, and a warning names the leg and the likely missing term;
4. otherwise plain GLS on the kept poses: on clean data the efficient estimator itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from calib.errors import CalibError
from calib.estimation.core import Fit, Solution, finish, gauss_newton, regauged, solve
from calib.estimation.observation import ObservationModel, free_unknowns, mahalanobis2
from calib.estimation.paper import SolverOptions
from calib.estimation.pose_model import PoseObservations
from calib.estimation.result import IdentificationResult, IterationRecord
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import check_frame
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode, WarningRecord

Array = NDArray[np.float64]
E = TypeVar("E")
DOF = 6  # residuals per pose of a pose tracker


@dataclass(frozen=True)
class RobustOptions:
    """Outlier handling.

    Attributes:
        huber_quantile: Huber's k is the chi-square(6) quantile of d^2 at this probability
            (0.99: 1 % of clean poses are down-weighted at all, mildly).
        false_alarm: probability of flagging any pose of a clean data set.
        max_outlier_fraction: beyond this fraction standing out, the model or the noise,
            not the poses, is wrong: nothing is rejected.
        large_everywhere: a robust variance scale above this (residuals twice the noise
            model on the median pose) is a model or noise error, not outliers. The median
            of n clean d^2 scatters by about 0.8 / sqrt(n) of itself, so 4 is far out of
            reach of clean data for any n >= 6.
        trend_alpha: significance of calib.statistics.leg_trends' per-leg slope and offset tests.
        reweight_rounds: Huber reweighting rounds (each a converged GLS solve).
    """

    huber_quantile: float = 0.99
    false_alarm: float = 0.01
    max_outlier_fraction: float = 0.25
    large_everywhere: float = 4.0
    trend_alpha: float = 1e-3
    reweight_rounds: int = 5

    def __post_init__(self) -> None:
        for name in ("huber_quantile", "false_alarm", "max_outlier_fraction", "trend_alpha"):
            value = getattr(self, name)
            if not 0 < value < 1:
                raise CalibError(f"robust {name}: must lie in (0, 1), got {value!r}")
        if not self.large_everywhere > 1:
            raise CalibError(f"robust large_everywhere: must be > 1, got {self.large_everywhere!r}")
        if self.reweight_rounds < 1:
            raise CalibError(f"robust reweight_rounds: must be >= 1, got {self.reweight_rounds!r}")


def standing_out_warning(
    obs: ObservationModel[E, Any],
    estimate: E,
    ropts: RobustOptions | None = None,
    fitted: bool = True,
) -> str | None:
    """One line naming the worst pose when some stand out at `estimate` by the rejection
    rule of identify_robust (robust scale, at most max_outlier_fraction), else None.

    For a plain GLS fit that failed the adequacy test: a blunder in one row shows there
    as a failed test, and the line of the row is what the user needs to look at. With
    `fitted` False, `estimate` is the nominal design of a fit that failed: the advice is
    then to check the row (gls-robust starts from the same fit and fails alike).
    """
    ropts = ropts or RobustOptions()
    n = len(obs)
    lin = obs.linearise(estimate)
    d2, dof = mahalanobis2(lin), lin.residuals.shape[1]
    scale = fit_scale(d2, free_unknowns(obs), dof)
    flagged = np.flatnonzero(d2 > scale * rejection_threshold(n, ropts.false_alarm, dof))
    if flagged.size == 0 or flagged.size > ropts.max_outlier_fraction * n:
        return None
    # A blunder drags the fit, so other poses stand out too: the worst one is named.
    worst = int(flagged[np.argmax(d2[flagged])])
    where = "at this fit" if fitted else "at the nominal design"
    advice = (
        "--method gls-robust rejects such poses and fits again"
        if fitted
        else "check that row, or remove it"
    )
    return (
        f"the largest pose residual is at line {csv_line(worst)}, "
        f"{math.sqrt(d2[worst] / (scale * dof)):.3g}x the median pose's ({flagged.size} "
        f"pose(s) stand out {where}): a blunder there? {advice}"
    )


def rejection_threshold(n: int, false_alarm: float, dof: int = DOF) -> float:
    """d^2 above which a pose is an outlier (scale 1): chi2(dof) upper quantile at
    false_alarm / n."""
    return float(chdtri(dof, false_alarm / n))


def robust_scale(d2: Array, model: Model) -> float:
    """fit_scale of pose data (6 residuals per pose, `model` identifiable unknowns)."""
    return fit_scale(d2, model, DOF)


def fit_scale(d2: Array, unknowns: int, dof: int) -> float:
    """median(d^2) over its clean-data median, at least 1 (a scale below 1 is not evidence).

    After the fit the expected d^2 is dof - unknowns/n (unknowns: the identifiable ones),
    so the chi-square median is scaled by it.
    """
    n = d2.size
    expected = float(chdtri(dof, 0.5)) * max(dof - unknowns / n, 1.0) / dof
    return max(1.0, float(np.median(d2)) / expected)


def identify_robust(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    noise: PoseNoise | None = None,
    options: SolverOptions | None = None,
    robust: RobustOptions | None = None,
    frame: str = "base",
) -> IdentificationResult:
    """GLS with outlier poses rejected and reported in `result.outliers` (module docstring).

    When the data point to a model error instead, nothing is rejected and
    `result.warnings` says "model error suspected", naming the leg and the missing term.
    """
    noise = _checked_noise(model, frame, noise)
    obs = PoseObservations(nominal, measurements, model, noise, tracker=frame == "tracker")
    return robust_fit(obs, options or SolverOptions(), robust or RobustOptions())


def robust_fit(
    obs: ObservationModel[E, Any], opts: SolverOptions, ropts: RobustOptions
) -> IdentificationResult[Any]:
    """identify_robust on any observation model (module docstring)."""
    obs.check_poses()
    n = len(obs)
    plain = solve(obs, opts)
    dof = plain.lin.residuals.shape[1]
    unknowns = free_unknowns(obs)
    # Huber-reweighted fits at the stated noise first: one blunder then no longer spreads
    # into every pose's residual before the robust scale is taken from them.
    k0 = float(np.sqrt(chdtri(dof, 1.0 - ropts.huber_quantile)))
    estimate, more = _huber_fits(obs, plain.estimate, opts, k0, ropts.reweight_rounds)
    trace = plain.trace + more
    scale = fit_scale(mahalanobis2(obs.linearise(estimate)), unknowns, dof)
    threshold = rejection_threshold(n, ropts.false_alarm, dof)
    notes: tuple[str, ...] = (
        f"outlier threshold: Mahalanobis^2 > {scale:.3g} x {threshold:.4g} (robust scale x "
        f"chi-square {dof} dof quantile, false-alarm probability {ropts.false_alarm} per "
        "data set)",
    )

    def declined(reason: str) -> IdentificationResult[Any]:
        warning = WarningRecord(
            WarningCode.MODEL_ERROR, f"model error suspected, no pose rejected: {reason}"
        )
        fit = Fit("gls-robust", plain.status, trace, notes=notes, warnings=(warning,))
        return finish(obs, plain.estimate, fit, plain.lin)

    if scale > ropts.large_everywhere:
        return declined(
            f"the residuals are {math.sqrt(scale):.3g}x the noise model on the median pose, "
            "not only on a few (an unmodelled error or noise larger than stated: try "
            "--noise estimate, --model 48, --frame tracker)"
        )
    k = float(np.sqrt(chdtri(dof, 1.0 - ropts.huber_quantile) * scale))
    rounds = ropts.reweight_rounds if scale > 1.0 else 0
    estimate, more = _huber_fits(obs, estimate, opts, k, rounds)
    trace = trace + more
    flagged = np.flatnonzero(mahalanobis2(obs.linearise(estimate)) > scale * threshold)
    if flagged.size > ropts.max_outlier_fraction * n:
        return declined(
            f"{flagged.size} of {n} poses stand out (more than "
            f"{ropts.max_outlier_fraction:.0%}); outliers are few by definition"
        )
    inliers = np.setdiff1d(np.arange(n), flagged)
    kept = obs.subset(inliers)
    kept.check_poses()
    # Plain GLS on the kept rows: on clean data this is the efficient estimator itself.
    refit: Solution[E] = regauged(kept, gauss_newton(kept, estimate, opts))
    trends = kept.trends(refit.estimate, ropts.trend_alpha)
    if trends:
        return declined("; ".join(trends))
    if flagged.size:
        rows = ", ".join(str(csv_line(int(i))) for i in flagged)
        notes += (f"rejected poses (their file lines): {rows}",)
    fit = Fit(
        "gls-robust", refit.status, trace + refit.trace, inliers=inliers,
        outliers=tuple(int(i) for i in flagged), notes=notes,
    )  # fmt: skip
    return finish(obs, refit.estimate, fit)


def _checked_noise(model: Model, frame: str, noise: PoseNoise | None) -> PoseNoise:
    """The noise to weight by, checked with the model and frame (one-line errors)."""
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError("noise: the robust estimator needs the tracker and encoder noise")
    noise.require_weighting()
    return noise


def _huber_fits(
    obs: ObservationModel[E, Any], estimate: E, opts: SolverOptions, k: float, rounds: int
) -> tuple[E, tuple[IterationRecord, ...]]:
    """`rounds` GLS fits, each with the poses weighted by Huber's k / max(d, k) (d the
    pose's Mahalanobis distance at the previous fit); the last estimate and their trace."""
    trace: tuple[IterationRecord, ...] = ()
    for _ in range(rounds):
        d = np.sqrt(mahalanobis2(obs.linearise(estimate)))
        found = gauss_newton(obs, estimate, opts, k / np.maximum(d, k))
        estimate, trace = found.estimate, trace + found.trace
    return estimate, trace
