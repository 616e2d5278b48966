"""Planning information of any chain machine (PUS, RSS, UPS through calib.mechanism.chains).

The per-pose blocks the exchange (calib.planning.exchange) chooses from, for a pose
tracker in the base frame: `B_j = L_j^-1 dr_j/dtheta` (6, model) of the chain observation
model (calib.estimation.chain_model) at noise-free data of the nominal, the encoders
from its inverse kinematics (m for PUS carriages, rad for RSS motors). Their sum
`F = sum_j B_j^T B_j` is the Fisher information whose inverse
calib.statistics.fisher.gauge_fixed_bound gives for the same poses.

Candidates: poses drawn uniformly in a box around the chains' home pose (mid-stroke of
every actuator), +-translation [m] and +-rotation [rad], reachable inside the stroke
(calib.mechanism.chains.sampling).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.estimation.chain_model import chain_linearise
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.sampling import reachable_poses
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.planning.candidates import PoseSet

Array = NDArray[np.float64]
_BATCHES = 20  # draws of `count` poses before a box too tight for the machine is refused


def chain_candidates(
    chains: ChainSet, count: int, translation: float, rotation: float, rng: np.random.Generator
) -> PoseSet:
    """`count` reachable poses (module doc) in the box [m], [rad] around home; InputError
    naming the box when fewer than `count` are found in 20 batches of `count` draws."""
    if count < 1 or not (translation >= 0 and rotation >= 0):
        raise InputError(
            f"candidates: need count >= 1 and a box >= 0, got {count}, {translation}, {rotation}"
        )
    p, R, drawn = reachable_poses(chains, count, rng, (translation, 1.0, rotation), count, _BATCHES)
    if len(p) == count:
        return PoseSet(p, R)
    found = len(p)
    raise InputError(
        f"candidates: only {found} of {drawn} poses in the box +-{translation:g} m, "
        f"+-{rotation:g} rad around home are reachable by the {chains.architecture} chains "
        f"(needed {count}); shrink the box"
    )


def chain_measurements(chains: ChainSet, poses: PoseSet) -> Measurements:
    """Noise-free base-frame data of `chains` at `poses`: the poses and their IK encoders."""
    q = chains.inverse_kinematics(poses.positions, poses.rotations)
    return Measurements(poses.positions, matrix_to_quat(poses.rotations), q)


def chain_information_blocks(chains: ChainSet, poses: PoseSet, noise: PoseNoise) -> Array:
    """B_j (n, 6, model) [1/SI]: each pose's whitened residual rows in theta (module doc);
    CalibError if `noise` cannot weight."""
    noise.require_weighting()
    lin = chain_linearise(chains, chain_measurements(chains, poses), noise)
    return lin.whitened_jacobian
