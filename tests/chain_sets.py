"""Chain sets of every kind the chain tests run on, and poses inside their strokes.

Each kind at its reference design and with a seeded error in every parameter (so no
test passes by a symmetry of the nominal), UPS with its full model 48.
"""

from __future__ import annotations

import numpy as np

from calib.mechanism.chains.fk import home_pose
from calib.mechanism.chains.interface import ChainSet, outside_stroke
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design, pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.rotations import rotvec_to_matrix

Array = np.ndarray

# A hidden error of 1 mm, 1 mrad and 1e-3 in the scales: far above round-off, small
# enough to keep every pose of `chain_poses` inside the stroke.
ERROR = 1e-3


def nominal_sets() -> dict[str, ChainSet]:
    """The reference machine of each kind, UPS 48, PUS 60, RSS 66, and PUS and RSS of 50 mm
    and 3 m base diameter (as tests/designs.py: tolerances are checked against scale)."""
    return {
        "ups": UpsChains(default_design(), 48),
        "pus": PusChains(default_pus_design(), 60),
        "rss": RssChains(rss_design()),
        "pus-micro": PusChains(pus_design(0.025, 0.015, 0.03, 0.01), 60),
        "rss-micro": RssChains(rss_design(0.025, 0.015, 0.03, 0.0075)),
        "pus-large": PusChains(pus_design(1.5, 0.9, 1.8, 0.6), 60),
        "rss-large": RssChains(rss_design(1.5, 0.9, 1.8, 0.45)),
    }


def size(chains: ChainSet) -> float:
    """The machine's size [m]: the platform joints' largest radius."""
    return float(np.max(np.linalg.norm(chains.platform_joints, axis=1)))


def perturbed(chains: ChainSet, seed: int) -> ChainSet:
    """`chains` with a seeded error of ERROR (scaled by the size for lengths) in every parameter."""
    rng = np.random.default_rng(seed)
    theta = chains.to_theta()
    names = chains.parameter_names()
    lengths = np.array(
        [not (n.startswith(("s_", "phi0")) or "t1" in n or "t2" in n) for n in names]
    )
    step = rng.normal(0.0, ERROR, theta.shape) * np.where(lengths, size(chains) / 0.3, 1.0)
    return chains.with_theta(theta + step)


def chain_poses(chains: ChainSet, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home (+-7 % of the size, +-0.07 rad) whose actuators are in the stroke."""
    p0, R0 = home_pose(chains)
    p = p0 + rng.uniform(-0.07, 0.07, (4 * n, 3)) * size(chains)
    R = rotvec_to_matrix(rng.uniform(-0.07, 0.07, (4 * n, 3))) @ R0
    q = chains.inverse_kinematics(p, R)
    inside = ~outside_stroke(chains.stroke, q).any(axis=1)
    keep = np.flatnonzero(inside)[:n]
    if keep.size < n:
        raise RuntimeError(f"only {keep.size} of {4 * n} poses inside the stroke")
    return p[keep], R[keep]
