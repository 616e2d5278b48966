"""Fidelity of a PUS or RSS bench: settled poses against the true chains' kinematics.

Gravity off, the loops carry no load: a settled pose is the forward kinematics of the
true chains at the encoder readings to round-off, and each loop's gap closes to it too
(bench.sim.fidelity does the same for UPS legs, and the gravity-on floor).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bench.sim.settled import Settled
from calib.mechanism.chains.fk import forward_kinematics, home_pose
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.rotations import pose_error, quat_to_matrix

Array = NDArray[np.float64]


def fk_pose_errors(true: ChainSet, settled: Settled) -> Array:
    """Settled pose minus FK_true(encoders) (n, 6): position [m], rotation vector [rad]."""
    fk = forward_kinematics(true, settled.encoders, *home_pose(true)).raise_on_failure()
    return pose_error(
        settled.positions, quat_to_matrix(settled.quaternions), fk.positions, fk.rotations
    )


def chain_residuals(true: ChainSet, settled: Settled) -> Array:
    """The true chains' constraint residuals (n, 6) [m] at the settled poses and encoders."""
    return true.residuals(settled.positions, quat_to_matrix(settled.quaternions), settled.encoders)
