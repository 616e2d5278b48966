"""Analytic base-frame campaigns for the tests of the paper's method (fixed seeds)."""

from __future__ import annotations

import numpy as np

from calib.mechanism.design import Design, Model
from calib.mechanism.fk import home_pose
from calib.mechanism.rotations import rotvec_to_matrix

Array = np.ndarray


def radius(design: Design) -> float:
    return float(np.max(np.linalg.norm(design.platform_joints, axis=1)))


def perturbed(design: Design, model: Model, rng: np.random.Generator) -> Design:
    """The 'real' machine: joints (and offsets for 42) off by ~1e-3 of the platform radius,
    scales (for 48) by ~1e-3."""
    theta = design.to_theta(42)
    delta = rng.normal(0.0, 1e-3 * radius(design), 42)
    if model == 36:
        delta[36:] = 0.0
    scales = 1.0 + (rng.normal(0.0, 1e-3, 6) if model == 48 else np.zeros(6))
    return design.with_theta(np.concatenate([theta + delta, scales]))


def poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home: +-10 % of the platform radius, +-0.1 rad."""
    p0, R0 = home_pose(design)
    p = p0 + rng.uniform(-0.1, 0.1, (n, 3)) * radius(design)
    return p, rotvec_to_matrix(rng.uniform(-0.1, 0.1, (n, 3))) @ R0
