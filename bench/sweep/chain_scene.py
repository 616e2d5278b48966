"""One simulated scene of a PUS or RSS sweep: a hidden-error draw and its poses, noise-free.

As bench.sweep.scene for UPS, with the chain bench's pieces: the true chains drawn by
bench.sim.chain_real (every parameter of every chain), the hidden measuring frames by
bench.sim.real.HiddenFrames (tracker frame), poses in the box of the sweep's workspace
(+-translation [m], +-rotation [rad] about home) that the chains reach inside the stroke
(bench.measure.campaign.sample_poses). With the MuJoCo simulator the nominal chains'
inverse kinematics is commanded and every pose settles on the chain bench
(bench.sim.chain_session); the analytic simulator takes the sampled poses as the true
ones and the true chains' inverse kinematics as the actuator readings. Validation poses
are the true machine's, with their true actuators.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench.measure.campaign import sample_poses
from bench.sim.chain_parameters import Chains
from bench.sim.chain_real import ChainPlatform
from bench.sim.real import HiddenFrames
from bench.sweep.chain_config import chain_errors, nominal
from bench.sweep.config import (
    KEY_FRAMES,
    KEY_POSES,
    KEY_TRUTH,
    KEY_VALIDATION,
    SweepConfig,
    rng_for,
)
from bench.sweep.scene import PoseScene
from calib.estimation.chain_gauge import chain_gauge_transforms, chains_in_gauge
from calib.estimation.gauge import frames_in_gauge, poses_in_gauge
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ChainScene(PoseScene):
    """One simulated hidden-error draw and pose set of a chain machine: the noise-free
    truth (bench.sweep.scene.PoseScene's fields, encoders in m or rad, then these).

    Attributes:
        nominal, true: the chains the controller believes and the hidden truth.
    """

    nominal: Chains
    true: Chains

    def gauge(self) -> tuple[Transform, Transform]:
        """(G, H) taking the true frames into the identification's gauge (identities in
        the base frame, which has none; calib.estimation.chain_gauge)."""
        if self.frames is None:
            return Transform.identity(), Transform.identity()
        return chain_gauge_transforms(self.true, self.nominal)

    def truth_in_gauge(self) -> tuple[ChainSet, Frames | None]:
        """The true chains and frames in the identification's gauge."""
        if self.frames is None:
            return self.true, None
        G, H = self.gauge()
        return chains_in_gauge(self.true, G, H), frames_in_gauge(self.frames, G, H)

    def poses_in_gauge(self, p: Array, R: Array) -> tuple[Array, Array]:
        """True platform poses p (n, 3), R (n, 3, 3) in the gauge frames."""
        return poses_in_gauge(p, R, *self.gauge())


def _box_poses(
    config: SweepConfig, chains: Chains, n: int, rng: np.random.Generator
) -> tuple[Array, Array]:
    """n poses (p (n, 3), R (n, 3, 3)) in the workspace box the chains reach."""
    radius = float(np.max(np.linalg.norm(chains.platform_joints, axis=1)))
    box = config.workspace
    return sample_poses(chains, n, rng, box.translation / radius, box.rotation)


def make_chain_scene(config: SweepConfig, n_index: int, draw: int) -> ChainScene:
    """Simulate chain scene (n_index, draw) once: draw the truth, sample and settle the poses."""
    reference = nominal(config)
    errors = chain_errors(config)
    true = errors.draw(reference, rng_for(config.seed, KEY_TRUTH, draw))
    frames = None
    if config.frame == "tracker":
        frames = HiddenFrames().draw(reference.design, rng_for(config.seed, KEY_FRAMES, draw))
    n = config.poses[n_index]
    rng = rng_for(config.seed, KEY_POSES, draw, n)
    if config.simulator == "mujoco":
        from bench.sim.chain_session import ChainSession

        p, R = _box_poses(config, reference, n, rng)
        platform = ChainPlatform(reference, true, config.seed, errors, frames)
        session = ChainSession(platform, threads=1)
        settled = session.settle(reference.inverse_kinematics(p, R), keep_states=False)
        p, quat, q = settled.positions, settled.quaternions, settled.encoders
        mp, mquat = settled.measured_positions, settled.measured_quaternions
    else:
        p, R = _box_poses(config, true, n, rng)
        q, quat = true.inverse_kinematics(p, R), matrix_to_quat(R)
        mp, mquat = p, quat
        if frames is not None:
            mp, mR = platform_in_tracker(frames, p, R)
            mquat = matrix_to_quat(mR)
    vp, vR = _box_poses(
        config, true, config.validation_poses, rng_for(config.seed, KEY_VALIDATION, draw)
    )
    return ChainScene(
        n_index, draw, frames, p, quat, q, mp, mquat, vp, vR, true.inverse_kinematics(vp, vR),
        reference, true,
    )  # fmt: skip
