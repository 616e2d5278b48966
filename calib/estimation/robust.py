"""Robust GLS: reject poses that stand out from the others, never hide a model error.

Under the noise model each pose's squared Mahalanobis residual `d_j^2 = r_j^T C_j^-1 r_j`
is about chi-square with 6 (fewer after the fit: 6 - P/n on average) degrees of freedom.

1. GLS on all poses (in the base or the tracker frame);
2. the robust scale: the median d^2 over its expected median, at least 1. A pose is an
   outlier only when it stands out from the *other* poses, `d_j^2 > scale * t` with `t`
   the chi-square(6) quantile at `false_alarm / n` (Bonferroni: a clean data set loses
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

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtri

from calib.errors import CalibError
from calib.estimation.gls import Estimate, finish, gauss_newton, minimum_poses, regauge, solve
from calib.estimation.paper import SolverOptions, check_distinct_poses
from calib.estimation.problem import linearise
from calib.estimation.result import IdentificationResult, IterationRecord
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import check_frame
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.leg_trends import LegTrend, critical_t, leg_trends
from calib.warning_records import WarningCode, WarningRecord

Array = NDArray[np.float64]
DOF = 6  # residuals per pose
# Median of chi-square(6) (scipy.special.chdtri(6, 0.5)).
_CHI2_6_MEDIAN = float(chdtri(DOF, 0.5))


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


def mahalanobis2(
    estimate: Estimate, measurements: Measurements, noise: PoseNoise, model: Model
) -> Array:
    """Squared Mahalanobis norms d_j^2 (n,) of the pose residuals at `estimate`."""
    lin = linearise(estimate.design, measurements, model, noise, estimate.frames)
    out: Array = np.sum(lin.whitened**2, axis=1)
    return out


def standing_out_warning(
    estimate: Estimate,
    measurements: Measurements,
    noise: PoseNoise,
    model: Model,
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
    n = len(measurements)
    d2 = mahalanobis2(estimate, measurements, noise, model)
    scale = robust_scale(d2, model)
    flagged = np.flatnonzero(d2 > scale * rejection_threshold(n, ropts.false_alarm))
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
        f"{math.sqrt(d2[worst] / (scale * DOF)):.3g}x the median pose's ({flagged.size} "
        f"pose(s) stand out {where}): a blunder there? {advice}"
    )


def rejection_threshold(n: int, false_alarm: float) -> float:
    """d^2 above which a pose is an outlier (scale 1): chi2(6) upper quantile at false_alarm / n."""
    return float(chdtri(DOF, false_alarm / n))


def robust_scale(d2: Array, model: Model) -> float:
    """median(d^2) over its clean-data median, at least 1 (a scale below 1 is not evidence).

    After the fit the expected d^2 is 6 - P/n, so the chi-square median is scaled by it.
    """
    n = d2.size
    expected = _CHI2_6_MEDIAN * max(DOF - model / n, 1.0) / DOF
    return max(1.0, float(np.median(d2)) / expected)


def model_error_trends(
    estimate: Estimate,
    measurements: Measurements,
    noise: PoseNoise,
    model: Model,
    alpha: float,
) -> tuple[str, ...]:
    """Per-leg messages where the residuals follow the displacement or carry an offset."""
    if len(measurements) < 3:
        return ()
    lin = linearise(estimate.design, measurements, model, noise, estimate.frames)
    C = lin.cholesky @ np.swapaxes(lin.cholesky, -1, -2)
    variance = np.diagonal(C, axis1=1, axis2=2)
    try:
        trends = leg_trends(lin.residuals, measurements.encoders, variance)
    except CalibError:  # a leg that does not move: nothing to say about its trend
        return ()
    limit = critical_t(len(measurements), alpha)
    return tuple(_describe(t, model) for t in trends if _significant(t, model, limit))


def _significant(t: LegTrend, model: Model, limit: float) -> bool:
    return abs(t.t) > limit or (model == 36 and abs(t.offset_t) > limit)


def _describe(t: LegTrend, model: Model) -> str:
    if abs(t.t) > abs(t.offset_t) or model != 36:
        return (
            f"leg {t.leg}: residuals follow its displacement (slope {t.slope:.3g} m/m, "
            f"t = {t.t:.3g}): its scale s_{t.leg} is missing"
            + (" (try --model 48)" if model != 48 else " (or a non-linear drive error)")
        )
    return (
        f"leg {t.leg}: residuals carry an offset ({t.offset * 1e6:.3g} um, t = "
        f"{t.offset_t:.3g}): its offset L0_{t.leg} is missing (try --model 42)"
    )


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
    opts = options or SolverOptions()
    ropts = robust or RobustOptions()
    need = minimum_poses(model, frame)
    check_distinct_poses(measurements, need)
    n = len(measurements)
    plain, status, trace = solve(nominal, measurements, model, noise, opts, frame)
    # Huber-reweighted fits at the stated noise first: one blunder then no longer spreads
    # into every pose's residual before the robust scale is taken from them.
    k0 = float(np.sqrt(chdtri(DOF, 1.0 - ropts.huber_quantile)))
    rounds = ropts.reweight_rounds
    estimate, more = _huber_fits(nominal, plain, measurements, model, noise, opts, k0, rounds)
    trace = trace + more
    scale = robust_scale(mahalanobis2(estimate, measurements, noise, model), model)
    threshold = rejection_threshold(n, ropts.false_alarm)
    notes: tuple[str, ...] = (
        f"outlier threshold: Mahalanobis^2 > {scale:.3g} x {threshold:.4g} (robust scale x "
        f"chi-square 6 dof quantile, false-alarm probability {ropts.false_alarm} per data set)",
    )

    def declined(reason: str) -> IdentificationResult:
        return finish(
            nominal, plain, measurements, model, noise, "gls-robust", status, trace,
            notes=notes, warnings=(WarningRecord(
                WarningCode.MODEL_ERROR, f"model error suspected, no pose rejected: {reason}"
            ),),
        )  # fmt: skip

    if scale > ropts.large_everywhere:
        return declined(
            f"the residuals are {math.sqrt(scale):.3g}x the noise model on the median pose, "
            "not only on a few (an unmodelled error or noise larger than stated: try "
            "--noise estimate, --model 48, --frame tracker)"
        )
    k = float(np.sqrt(chdtri(DOF, 1.0 - ropts.huber_quantile) * scale))
    rounds = ropts.reweight_rounds if scale > 1.0 else 0
    estimate, more = _huber_fits(nominal, estimate, measurements, model, noise, opts, k, rounds)
    trace = trace + more
    flagged = np.flatnonzero(mahalanobis2(estimate, measurements, noise, model) > scale * threshold)
    if flagged.size > ropts.max_outlier_fraction * n:
        return declined(
            f"{flagged.size} of {n} poses stand out (more than "
            f"{ropts.max_outlier_fraction:.0%}); outliers are few by definition"
        )
    inliers = np.setdiff1d(np.arange(n), flagged)
    kept = measurements.subset(inliers)
    check_distinct_poses(kept, need)
    # Plain GLS on the kept rows: on clean data this is the efficient estimator itself.
    estimate, status, more = gauss_newton(nominal, estimate, kept, model, noise, opts)
    estimate = regauge(nominal, estimate)
    trends = model_error_trends(estimate, kept, noise, model, ropts.trend_alpha)
    if trends:
        return declined("; ".join(trends))
    if flagged.size:
        rows = ", ".join(str(csv_line(int(i))) for i in flagged)
        notes += (f"rejected poses (their file lines): {rows}",)
    return finish(
        nominal, estimate, measurements, model, noise, "gls-robust", status, trace + more,
        inliers=inliers, outliers=tuple(int(i) for i in flagged), notes=notes,
    )  # fmt: skip


def _checked_noise(model: Model, frame: str, noise: PoseNoise | None) -> PoseNoise:
    """The noise to weight by, checked with the model and frame (one-line errors)."""
    check_model(model)
    check_frame(frame)
    if noise is None:
        raise CalibError("noise: the robust estimator needs the tracker and encoder noise")
    noise.require_weighting()
    return noise


def _huber_fits(
    nominal: Design,
    estimate: Estimate,
    measurements: Measurements,
    model: Model,
    noise: PoseNoise,
    opts: SolverOptions,
    k: float,
    rounds: int,
) -> tuple[Estimate, tuple[IterationRecord, ...]]:
    """`rounds` GLS fits, each with the poses weighted by Huber's k / max(d, k) (d the
    pose's Mahalanobis distance at the previous fit); the last estimate and their trace."""
    trace: tuple[IterationRecord, ...] = ()
    for _ in range(rounds):
        d = np.sqrt(mahalanobis2(estimate, measurements, noise, model))
        estimate, _, more = gauss_newton(
            nominal, estimate, measurements, model, noise, opts, k / np.maximum(d, k)
        )
        trace = trace + more
    return estimate, trace
