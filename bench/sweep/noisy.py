"""One trial's noisy pose data on a sweep scene of any machine (bench.sim.sensors)."""

from __future__ import annotations

import dataclasses

import numpy as np

from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sweep.config import SweepConfig
from bench.sweep.scene import PoseScene
from calib.mechanism.terms import Covariates
from calib.observations.poses import Measurements


def noisy_poses(
    config: SweepConfig,
    level: int,
    scene: PoseScene,
    rng: np.random.Generator,
    covariates: Covariates | None = None,
) -> Measurements:
    """One trial's pose-tracker data: tracker noise of level `level` on the scene's
    noise-free measured poses, then encoder noise on its readings (in that order), with
    the campaign's recorded `covariates` (terms)."""
    noise = config.noise(level)
    tracker = TrackerModel(
        position_sigma=noise.sigma_position, orientation_sigma=noise.sigma_rotation
    )
    if config.frame == "tracker":
        # In its own frame the tracker stands at the origin (the distance term's reference).
        tracker = dataclasses.replace(tracker, location=(0.0, 0.0, 0.0))
    encoder = EncoderModel(noise_sigma=config.sigma_encoder)
    p, quat = tracker.sample(scene.measured_positions, scene.measured_quaternions, rng)
    return Measurements(p, quat, encoder.read(scene.encoders, rng), {}, covariates)
