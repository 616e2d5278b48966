"""Poses inside a design's stroke, for the forward-kinematics tests (fixed seeds)."""

from __future__ import annotations

import numpy as np

from calib.mechanism.design import Design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix

Array = np.ndarray


def workspace_poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home (+-10 % of the platform radius, +-0.1 rad) kept inside the stroke."""
    p0, R0 = home_pose(design)
    radius = float(np.max(np.linalg.norm(design.platform_joints, axis=1)))
    p = p0 + rng.uniform(-0.1, 0.1, (4 * n, 3)) * radius
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (4 * n, 3))) @ R0
    q = inverse_kinematics(design, p, R)
    assert design.stroke is not None
    inside = np.all((q >= design.stroke[0]) & (q <= design.stroke[1]), axis=1)
    assert inside.sum() >= n
    keep = np.flatnonzero(inside)[:n]
    return p[keep], R[keep]
