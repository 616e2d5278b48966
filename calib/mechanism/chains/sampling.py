"""Poses a chain machine reaches: drawn uniformly in a box around its home pose.

Each position coordinate within +-reach * scale [m] of home, each rotation-vector
component within +-turn [rad] (applied before the home rotation), kept where every chain
reaches its platform joint inside the stroke.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.chains.fk import home_pose
from calib.mechanism.chains.interface import ChainSet, outside_stroke
from calib.mechanism.rotations import rotvec_to_matrix

Array = NDArray[np.float64]


def reachable_poses(
    chains: ChainSet,
    n: int,
    rng: np.random.Generator,
    box: tuple[float, float, float],
    batch: int,
    rounds: int,
) -> tuple[Array, Array, int]:
    """Up to n reachable poses p (k, 3) [m], R (k, 3, 3) and the number drawn, from at
    most `rounds` draws of `batch` poses in the box (reach, scale, turn) (module doc);
    k < n when too few are reachable (the caller names its box)."""
    reach, scale, turn = box
    p0, R0 = home_pose(chains)
    kept_p, kept_R, count, drawn = [], [], 0, 0
    while drawn < rounds * batch:
        drawn += batch
        p = p0 + rng.uniform(-reach, reach, (batch, 3)) * scale
        R = rotvec_to_matrix(rng.uniform(-turn, turn, (batch, 3))) @ R0
        q = chains.inverse_kinematics(p, R, strict=False)
        ok = np.all(np.isfinite(q), axis=1) & ~outside_stroke(chains.stroke, q).any(axis=1)
        kept_p.append(p[ok])
        kept_R.append(R[ok])
        count += int(ok.sum())
        if count >= n:
            break
    return np.concatenate(kept_p)[:n], np.concatenate(kept_R)[:n], drawn
