"""Analytic reflector campaigns in a tracker's frame, for the point tests (fixed seeds)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import Design
from calib.mechanism.frames import Transform
from calib.mechanism.ik import inverse_kinematics
from calib.observations.points import PointMeasurements, PointNoise
from tests.tracker_data import radius

Array = NDArray[np.float64]


def targets_for(design: Design, k: int, rng: np.random.Generator) -> Array:
    """k reflectors within the platform's radius, up to half a radius above it."""
    r = radius(design)
    c = rng.uniform(-0.8, 0.8, (k, 3)) * r
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    return c


def measure(
    truth: Design,
    targets: Array,
    base_in_tracker: Transform,
    p: Array,
    R: Array,
    noise: PointNoise | None = None,
    rng: np.random.Generator | None = None,
) -> PointMeasurements:
    q = inverse_kinematics(truth, p, R)
    y = (np.einsum("nab,kb->nka", R, targets) + p[:, None, :]) @ base_in_tracker.rotation.T
    y = y + base_in_tracker.position
    if noise is not None and rng is not None:
        y = y + rng.normal(0.0, noise.sigma_point, y.shape)
        q = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return PointMeasurements(y, q)
