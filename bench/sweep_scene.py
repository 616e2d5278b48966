"""One simulated scene of a sweep: a hidden-error draw and its poses, noise-free."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench.real import HiddenErrors
from bench.sweep_config import KEY_POSES, KEY_TRUTH, KEY_VALIDATION, SweepConfig, rng_for
from calib.geometry import Design, default_design
from calib.kinematics import inverse_kinematics
from calib.rotations import quat_to_matrix

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Scene:
    """One simulated hidden-error draw and pose set: the noise-free truth.

    Attributes:
        n_index, draw: which scene.
        true: the hidden true design.
        positions (n, 3) [m], quaternions (n, 4) wxyz, encoders (n, 6) [m]: settled
            calibration poses and readings, noise-free.
        val_positions (v, 3) [m], val_rotations (v, 3, 3), val_encoders (v, 6) [m]:
            validation poses and their true leg displacements.
    """

    n_index: int
    draw: int
    true: Design
    positions: Array
    quaternions: Array
    encoders: Array
    val_positions: Array
    val_rotations: Array
    val_encoders: Array


def make_scene(config: SweepConfig, n_index: int, draw: int) -> Scene:
    """Simulate scene (n_index, draw) once: draw the truth, sample and settle the poses."""
    nominal = default_design()
    errors = HiddenErrors(config.joint_sigma, config.offset_sigma)
    true = errors.draw(nominal, rng_for(config.seed, KEY_TRUTH, draw))
    n = config.poses[n_index]
    p, quat = config.workspace.sample(nominal, n, rng_for(config.seed, KEY_POSES, draw, n))
    vp, vquat = config.workspace.sample(
        nominal, config.validation_poses, rng_for(config.seed, KEY_VALIDATION, draw)
    )
    vR = quat_to_matrix(vquat)
    if config.simulator == "mujoco":
        from bench.real import RealPlatform
        from bench.session import Session

        session = Session(RealPlatform(nominal, true, config.seed, errors), threads=1)
        settled = session.settle_poses(p, quat)
        p, quat, q = settled.positions, settled.quaternions, settled.encoders
    else:
        q = inverse_kinematics(true, p, quat_to_matrix(quat))
    return Scene(n_index, draw, true, p, quat, q, vp, vR, inverse_kinematics(true, vp, vR))
