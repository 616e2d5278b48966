"""A later campaign of a point tracker re-registered: base_in_tracker with the geometry and
the targets fixed (a calibration result).

The one held-out flow (calib.estimation.validation.evaluate) on the point observation
model in the tracker frame: a Kabsch fit of the points predicted by forward kinematics to
the measured ones, then the one core's Gauss-Newton on the six frame columns only, as
pose data's registration (calib.estimation.pose_model.register_frames).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.estimation.held_out import PointRegistration
from calib.estimation.point_problem import PointObservations
from calib.estimation.validation import evaluate
from calib.mechanism.design import Design, Model, as_model
from calib.observations.points import PointMeasurements, PointNoise

Array = NDArray[np.float64]


def register_points(
    design: Design,
    targets: Array,
    m: PointMeasurements,
    noise: PointNoise,
    source: str = "point measurements",
    variances: tuple[int, Array, Array | None] | None = None,
) -> PointRegistration:
    """base_in_tracker with the geometry and targets (m, 3) [m] fixed (module docstring);
    `variances` (calib.estimation.validation.geometry_variances): the geometry's share."""
    model: Model = 36 if variances is None else as_model(variances[0])
    obs = PointObservations(design, m, model, noise, targets, True, source)
    return evaluate(obs, variances)
