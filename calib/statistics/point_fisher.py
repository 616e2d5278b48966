"""Fisher information and Cramer-Rao bound of point-tracker data (gauge-fixed).

At true poses (p, R) in the base frame, with the design's inverse kinematics as the
encoder readings, the whitened Jacobian of calib.estimation.point_problem gives the information
`F = sum_j G_j^T C_j^-1 G_j` over theta, base_in_tracker (tracker frame) and the targets;
the bound of the gauge-fixed parameters is `U (U^T F U)^-1 U^T` (calib.estimation.gauge), of which
the theta block is returned.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.estimation.point_identify import gauge_basis, point_names
from calib.estimation.point_problem import point_linearise
from calib.mechanism.design import Design, Model, check_model
from calib.mechanism.frames import Transform
from calib.mechanism.ik import inverse_kinematics
from calib.observations.points import PointMeasurements, PointNoise
from calib.statistics.rank import gauge_fixed_covariance

Array = NDArray[np.float64]


def point_information_blocks(
    design: Design,
    targets: ArrayLike,
    p: ArrayLike,
    R: ArrayLike,
    noise: PointNoise,
    model: Model = 36,
    base_in_tracker: Transform | None = None,
) -> Array:
    """Per-pose whitened Jacobians (n, 3m, P) at true poses (n, 3), (n, 3, 3) [base frame].

    Sum of `B_j^T B_j` over poses is the Fisher information; planners add them pose by pose.
    """
    check_model(model)
    c = np.asarray(targets, dtype=float)
    p_arr, R_arr = np.asarray(p, dtype=float), np.asarray(R, dtype=float)
    q = inverse_kinematics(design, p_arr, R_arr)
    tb = Transform.identity() if base_in_tracker is None else base_in_tracker
    y = (np.einsum("nab,kb->nka", R_arr, c) + p_arr[:, None, :]) @ tb.rotation.T + tb.position
    lin = point_linearise(
        design, c, base_in_tracker, PointMeasurements(y, q), model, noise, (p_arr, R_arr)
    )
    return lin.whitened_jacobian


def point_cramer_rao_bound(
    design: Design,
    targets: ArrayLike,
    p: ArrayLike,
    R: ArrayLike,
    noise: PointNoise,
    model: Model = 36,
    base_in_tracker: Transform | None = None,
    reference: Design | None = None,
) -> Array:
    """The bound (model, model) [SI^2] of the gauge-fixed theta from point data.

    `reference`: the nominal design whose gauge is kept (default `design`). Raises
    IdentifiabilityError naming the directions the poses cannot determine.
    """
    B = point_information_blocks(design, targets, p, R, noise, model, base_in_tracker)
    k = B.shape[1] // 3
    tracker = base_in_tracker is not None
    U = gauge_basis(design if reference is None else reference, model, k, tracker)
    W = B.reshape(-1, B.shape[-1])
    full, _ = gauge_fixed_covariance(
        W, point_names(model, k, tracker), "point Fisher information", U
    )
    out: Array = full[:model, :model]
    return out
