"""One simulated scene of a sweep: a hidden-error draw and its poses, noise-free.

With a point tracker the draw includes the reflectors (true and nominal positions) and
the scene keeps what a noise-free point tracker reads, y = T_tb (p + R c_k): MuJoCo's
position sensors (mjcf.builder), or the same expression in the analytic simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from bench.sim.real import HiddenFrames, PointTargets
from bench.sim.terms import TermCampaign, campaign_terms
from bench.sweep.config import (
    KEY_FRAMES,
    KEY_LOAD,
    KEY_POSES,
    KEY_TARGETS,
    KEY_TERMS,
    KEY_TRUTH,
    KEY_VALIDATION,
    SweepConfig,
    rng_for,
)
from calib.mechanism.design import N_LEGS, Design, default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.mechanism.terms import Covariates
from mjcf.physical import true_displacements

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PoseScene:
    """What a scene of any machine holds: its poses and readings, noise-free.

    Attributes:
        n_index, draw: which scene.
        frames: the hidden measuring frames (tracker frame), None in the base frame.
        positions (n, 3) [m], quaternions (n, 4) wxyz: settled calibration poses of the
            platform in the base frame; encoders (n, 6) [m, or rad for RSS motors]: their
            readings, noise-free.
        measured_positions (n, 3) [m], measured_quaternions (n, 4): what a noise-free
            tracker reads there (the target in the tracker frame; the poses above in the
            base frame).
        val_positions (v, 3) [m], val_rotations (v, 3, 3), val_encoders (v, 6):
            validation poses and their true actuators (leg displacements [m]).
    """

    n_index: int
    draw: int
    frames: Frames | None
    positions: Array
    quaternions: Array
    encoders: Array
    measured_positions: Array
    measured_quaternions: Array
    val_positions: Array
    val_rotations: Array
    val_encoders: Array


@dataclass(frozen=True, eq=False)
class Scene(PoseScene):
    """One simulated hidden-error draw and pose set of a UPS machine: the noise-free truth
    (PoseScene's fields, then these).

    Attributes:
        true: the hidden true design.
        targets: the point tracker's reflectors (true and nominal), None for a pose tracker.
        measured_points (n, m, 3) [m]: what a noise-free point tracker reads (tracker
            frame, or base frame); m = 0 for a pose tracker.
        covariates: the temperature, approach directions and payload masses recorded
            (with hidden or identified terms), else None. term_truth: the hidden
            coefficients by term (bench.sim.terms; the slides stand longer by them, the
            encoders read the drives; compliance: the springs of bench.sim.load).
    """

    true: Design
    targets: PointTargets | None = None
    measured_points: Array | None = None
    covariates: Covariates | None = None
    term_truth: dict[str, Array] = field(default_factory=dict)


def make_scene(config: SweepConfig, n_index: int, draw: int) -> Scene:
    """Simulate scene (n_index, draw) once: draw the truth, sample and settle the poses."""
    nominal = default_design()
    errors = config.hidden_errors()
    true = errors.draw(nominal, rng_for(config.seed, KEY_TRUTH, draw))
    frames = None
    if config.frame == "tracker":
        frames = HiddenFrames().draw(nominal, rng_for(config.seed, KEY_FRAMES, draw))
    targets = None
    if config.tracker == "points":
        targets = config.hidden_targets().draw(nominal, rng_for(config.seed, KEY_TARGETS, draw))
        if frames is not None:  # reflectors, no target frame (as bench.run.campaign)
            frames = Frames(frames.base_in_tracker, Transform.identity())
    n = config.poses[n_index]
    p, quat = config.workspace.sample(nominal, n, rng_for(config.seed, KEY_POSES, draw, n))
    vp, vquat = config.workspace.sample(
        nominal, config.validation_poses, rng_for(config.seed, KEY_VALIDATION, draw)
    )
    vR = quat_to_matrix(vquat)
    R = quat_to_matrix(quat)
    command = inverse_kinematics(nominal, p, R)  # what the session commands (nominal IK)
    campaign = _terms(config, draw, command, true)
    compliance = None
    if config.loading.active:
        compliance = config.loading.compliance(rng_for(config.seed, KEY_LOAD, draw))
    if config.simulator == "mujoco":
        from bench.sim.real import RealPlatform
        from bench.sim.session import Session

        platform = RealPlatform(nominal, true, config.seed, errors, frames, targets)
        loading = config.loading
        options = None
        if compliance is not None:
            options = loading.options(true, compliance)
        session = Session(platform, options, threads=1, payloads=loading.masses)
        drive = command if campaign is None else campaign.drive(command)
        settled = session.settle(drive, levels=loading.pose_levels(n))
        p, quat, q = settled.positions, settled.quaternions, settled.encoders
        mp, mquat = settled.measured_positions, settled.measured_quaternions
        points = settled.measured_points
    else:
        q = true_displacements(true, p, R)
        mp, mquat = p, quat
        if frames is not None:
            mp, mR = platform_in_tracker(frames, p, R)
            mquat = matrix_to_quat(mR)
        c = np.zeros((0, 3)) if targets is None else targets.true
        points = np.einsum("nab,kb->nka", R, c) + p[:, None, :]
        if frames is not None:
            points = frames.base_in_tracker.apply(points)
    covariates, term_truth = None, {}
    if campaign is not None:  # the slides stand longer by the terms; the encoders read the drives
        q = q - campaign.extension / true.leg_scales
        covariates = Covariates(
            np.repeat(campaign.sensed[:, None], N_LEGS, 1),
            campaign.directions,
            config.loading.pose_mass(n),
        )
        term_truth = dict(campaign.coefficients)
        if compliance is not None:  # the springs, realised by physics (mjcf.compliance)
            term_truth["compliance"] = compliance
    return Scene(
        n_index, draw, frames, p, quat, q, mp, mquat, vp, vR, true_displacements(true, vp, vR),
        true, targets, points, covariates, term_truth,
    )  # fmt: skip


def _terms(config: SweepConfig, draw: int, command: Array, true: Design) -> TermCampaign | None:
    """The draw's hidden thermal growth and backlash (None without any term): approach
    directions from home, as the session settles every pose from home."""
    hidden = config.hidden_terms
    if not (hidden.active or config.terms or config.loading.active):
        return None
    nominal = default_design()
    p0, R0 = home_pose(nominal)
    home = inverse_kinematics(nominal, p0[None], R0[None])[0]
    words = rng_for(config.seed, KEY_TERMS, draw).integers(0, 2**63, 2)
    seeds = (int(words[0]), int(words[1]))
    return campaign_terms(hidden, command, home, true.leg_scales, seeds)
