"""Analytic measurement campaigns in a tracker's frame, for the calib tests (fixed seeds)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import Design, Model
from calib.mechanism.fk import home_pose
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import Measurements

Array = NDArray[np.float64]


def radius(design: Design) -> float:
    return float(np.mean(np.linalg.norm(design.platform_joints, axis=1)))


def perturbed(nominal: Design, model: Model, rng: np.random.Generator) -> Design:
    """Joints 1e-3 radius off, and per model leg offsets (1e-3 radius) and scales (1e-3)."""
    delta = np.concatenate([rng.normal(0.0, 1e-3 * radius(nominal), 42), rng.normal(0.0, 1e-3, 6)])
    if model < 48:
        delta[42:] = 0.0
    if model < 42:
        delta[36:42] = 0.0
    return nominal.with_theta(nominal.to_theta(48) + delta)


def random_frames(design: Design, rng: np.random.Generator, upside_down: bool = False) -> Frames:
    """A tracker 3-8 radii away in any direction and orientation; a target near the platform.

    `upside_down` turns the tracker's z axis to point down (a ceiling mount).
    """
    r = radius(design)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    R_tb = rotvec_to_matrix(rng.normal(0.0, 1.5, 3))
    if upside_down and R_tb[2, 2] > 0:
        # Turned about the tracker's x axis: the base's z axis then points down in it.
        R_tb = rotvec_to_matrix(np.array([np.pi, 0.0, 0.0])) @ R_tb
    base_in_tracker = Transform(direction * rng.uniform(3.0, 8.0) * r, R_tb)
    marker = Transform(rng.uniform(-0.5, 0.5, 3) * r, rotvec_to_matrix(rng.normal(0.0, 1.5, 3)))
    return Frames(base_in_tracker, marker)


def poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home: +-10 % of the platform radius, +-0.15 rad."""
    p0, R0 = home_pose(design)
    p = p0 + rng.uniform(-0.1, 0.1, (n, 3)) * radius(design)
    return p, rotvec_to_matrix(rng.uniform(-0.15, 0.15, (n, 3))) @ R0


def campaign(
    truth: Design,
    frames: Frames,
    p: Array,
    R: Array,
    noise: PoseNoise | None = None,
    rng: np.random.Generator | None = None,
) -> Measurements:
    """Tracker-frame measurements of true poses (noise-free unless `noise` and `rng`)."""
    q = inverse_kinematics(truth, p, R)
    p_t, R_t = platform_in_tracker(frames, p, R)
    if noise is None or rng is None:
        return Measurements(p_t, matrix_to_quat(R_t), q)
    return sample_measurements(p_t, R_t, q, noise, rng)
