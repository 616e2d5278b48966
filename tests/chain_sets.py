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
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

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


def noisy_measurements(
    true: ChainSet, n: int, noise: PoseNoise, rng: np.random.Generator
) -> Measurements:
    """Poses the true chains reach, measured with the pose tracker's and encoders' noise
    (position per axis, a small rotation R <- exp(w) R in base axes, each actuator)."""
    p, R = chain_poses(true, n, rng)
    q = true.inverse_kinematics(p, R)
    p_meas = p + rng.normal(0.0, noise.sigma_position, p.shape)
    R_meas = rotvec_to_matrix(rng.normal(0.0, noise.sigma_rotation, p.shape)) @ R
    q_meas = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return Measurements(p_meas, matrix_to_quat(R_meas), q_meas)


def in_tracker_frame(m: Measurements, frames: Frames) -> Measurements:
    """Base-frame platform poses as a target's poses in the tracker frame,
    T_tm = T_tb T_bp T_pm."""
    tb, pm = frames.base_in_tracker, frames.marker_in_platform
    R_tm = tb.rotation @ m.rotations @ pm.rotation
    p_tm = (m.positions + m.rotations @ pm.position) @ tb.rotation.T + tb.position
    return Measurements(p_tm, matrix_to_quat(R_tm), m.encoders, m.metadata, m.covariates)


# A tracker standing in the room and a target off the platform origin.
HIDDEN_FRAMES = Frames(
    Transform(np.array([2.0, -1.0, 0.5]), rotvec_to_matrix(np.array([0.3, -0.2, 1.0]))),
    Transform(np.array([0.05, 0.02, 0.1]), rotvec_to_matrix(np.array([0.1, 0.2, -0.3]))),
)
