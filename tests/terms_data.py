"""Analytic campaigns with planted non-geometric terms, for the calib tests (fixed seeds)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.design import Design
from calib.mechanism.frames import Frames, platform_in_tracker
from calib.mechanism.ik import leg_lengths
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.mechanism.terms import Covariates, Load, TermSettings, leg_forces
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import Measurements
from tests.tracker_data import radius

Array = NDArray[np.float64]
SETTINGS = TermSettings(20.0, Load(200.0, (0.01, -0.02, 0.05)))


def planted(design: Design, rng: np.random.Generator) -> dict[str, Array]:
    """Per-leg coefficients of a plausible size: 5-15 um/K, 5-30 um, 1e-9..5e-9 m/N
    (scaled with the machine's radius)."""
    r = radius(design) / 0.3
    return {
        "thermal": rng.uniform(5e-6, 15e-6, 6) * r,
        "backlash": rng.uniform(5e-6, 30e-6, 6) * r,
        "compliance": rng.uniform(1e-9, 5e-9, 6) * r,
    }


def covariates(n: int, rng: np.random.Generator, masses: bool = True) -> Covariates:
    """A 4 K warm-up along the campaign, random approach directions, payloads 0..1 of 200 kg."""
    T = 20.0 + 4.0 * (1.0 - np.exp(-np.arange(n) / (n / 3)))
    direction = rng.choice([-1.0, 1.0], (n, 6))
    mass = SETTINGS.load.mass * rng.choice([0.0, 0.5, 1.0], n) if SETTINGS.load and masses else None
    return Covariates(np.repeat(T[:, None], 6, 1), direction, mass)


def term_campaign(
    truth: Design,
    coefficients: dict[str, Array],
    p: Array,
    R: Array,
    cov: Covariates,
    frames: Frames | None = None,
) -> Measurements:
    """Noise-free readings q with L0 + s q + terms = |l| at the true poses."""
    length = leg_lengths(truth, p, R)
    extra = np.zeros_like(length)
    if "thermal" in coefficients and cov.temperature is not None:
        extra += coefficients["thermal"] * (cov.temperature - SETTINGS.temperature_ref)
    if "backlash" in coefficients and cov.direction is not None:
        extra += coefficients["backlash"] * cov.direction
    if "compliance" in coefficients:
        assert SETTINGS.load is not None
        mass = cov.mass if cov.mass is not None else np.full(len(p), SETTINGS.load.mass)
        extra += coefficients["compliance"] * leg_forces(truth, p, R, mass, SETTINGS.load)
    q = (length - truth.leg_offsets - extra) / truth.leg_scales
    if frames is None:
        return Measurements(p, matrix_to_quat(R), q, {}, cov)
    p_t, R_t = platform_in_tracker(frames, p, R)
    return Measurements(p_t, matrix_to_quat(R_t), q, {}, cov)


def noisy(m: Measurements, noise: PoseNoise, rng: np.random.Generator) -> Measurements:
    """`m` (base-frame poses) with tracker and encoder noise drawn from `rng`, its
    covariates kept."""
    out = sample_measurements(m.positions, quat_to_matrix(m.quaternions), m.encoders, noise, rng)
    return Measurements(out.positions, out.quaternions, out.encoders, out.metadata, m.covariates)
