"""The identified parameters' covariance, recomputed from the calibration campaign.

The result JSON holds each parameter's std, not their covariance, and the accuracy map
needs the covariance (the joints are strongly correlated: diag(std^2) overstates the
predicted pose std many times). It is the inverse Fisher information of the calibration
poses at the result, weighted by the noise the result states, in the gauge of the
identification (the null space of the 12 gauge conditions at the nominal, with the
frames): what calib identify reported. Accumulated chunk by chunk for pose data
(calib.estimation.gls_large.normal_equations: memory bounded at any number of poses). When the
noise was assumed, scaled by the result's variance factor, as calib identify scales its
std. The report compares sqrt(diag) with the result's `parameter_std`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError
from calib.estimation.core import covariance_at
from calib.estimation.gauge import allowed_directions
from calib.estimation.gls_large import normal_equations
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.point_procedure import ASSUMED_POINT_NOISE
from calib.estimation.problem import N_FRAME
from calib.mechanism.design import Design, Model
from calib.mechanism.frames import Frames, Transform
from calib.observations.noise import noise_from_metadata
from calib.observations.points import PointMeasurements, PointNoise, point_noise_from_metadata
from calib.observations.poses import Measurements

Array = NDArray[np.float64]


def _variance_factor(result: dict[str, Any]) -> float:
    """The factor calib identify scaled the std by (assumed noise), else 1."""
    fit = result.get("adequacy")
    if result.get("noise_origin") != "assumed" or not isinstance(fit, dict):
        return 1.0
    value = fit.get("variance_factor")
    return float(value) if isinstance(value, (int, float)) and value > 0 else 1.0


def _inverse(N: Array, U: Array | None) -> Array | None:
    """U N^-1 U^T (N in the coordinates of U), None when N is singular."""
    try:
        inv = np.asarray(np.linalg.inv(N), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    out: Array = inv if U is None else U @ inv @ U.T
    return out


def pose_covariance(
    nominal: Design,
    identified: Design,
    frames: Frames | None,
    m: Measurements,
    model: Model,
    result: dict[str, Any],
    kept: NDArray[np.intp],
) -> Array | None:
    """(model, model) covariance of theta [SI^2] from the poses `kept` of the campaign."""
    noise = noise_from_metadata(result, "result") or ASSUMED_NOISE
    if not noise.can_weight:
        noise = ASSUMED_NOISE
    U = None if frames is None else allowed_directions(nominal, model, N_FRAME)
    N = normal_equations(identified, frames, m.subset(kept), model, noise, U)[0]
    cov = _inverse(N, U)
    return None if cov is None else cov[:model, :model] * _variance_factor(result)


def point_covariance(
    nominal: Design,
    identified: Design,
    targets: Array,
    base_in_tracker: Transform | None,
    m: PointMeasurements,
    model: Model,
    result: dict[str, Any],
    kept: NDArray[np.intp],
) -> Array | None:
    """(model, model) covariance of theta [SI^2] of a point campaign's poses `kept`: the
    one core's (calib.estimation.core.covariance_at) at the result."""
    noise: PointNoise = point_noise_from_metadata(result, "result") or ASSUMED_POINT_NOISE
    tracker = base_in_tracker is not None
    obs = PointObservations(nominal, m.subset(kept), model, noise, targets, tracker, "result")
    lin = obs.linearise(PointEstimate(identified, base_in_tracker, targets))
    try:
        cov = covariance_at(obs, lin)[0]
    except IdentifiabilityError:
        return None
    return cov[:model, :model] * _variance_factor(result)


def std_mismatch(covariance: Array, result: dict[str, Any]) -> float | None:
    """The largest |sqrt(diag) / parameter_std - 1| over the parameters the result gives
    a std for (None when it gives none): how far the recomputed covariance is from the
    one calib identify reported (a paper-method result's std are its own)."""
    std = result.get("parameter_std")
    if not isinstance(std, list) or len(std) != covariance.shape[0]:
        return None
    given = np.array([v if isinstance(v, (int, float)) else np.nan for v in std], float)
    ok = np.isfinite(given) & (given > 0)
    if not ok.any():
        return None
    mine = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    return float(np.max(np.abs(mine[ok] / given[ok] - 1.0)))
