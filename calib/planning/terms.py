"""Non-geometric terms in pose planning (DESIGN.md, "Non-geometric terms").

A term enters the planner's information where its covariate is known before the campaign:

- compliance: the leg forces f_ij of the nominal's load (or of planned payload levels,
  fractions of its mass, a `mass` column in the plan) at each candidate pose, with the
  nominal geometry. A candidate is a (pose, payload level) pair; its whitened block gains
  the six columns `L_j^-1 e_i f_ij` (leg i's row), so the exchange weighs them.
- backlash: the approach directions d_ij are a choice of the campaign, not of the pose:
  with d independent of the poses and balanced, the expected information of the six
  coefficients is block-diagonal and decoupled from the rest, so the exchange chooses the
  poses without them; calib.planning.ordering then orders the chosen poses so that the
  directions their moves imply (each leg from the previous row's command, the first row
  from home) cover both directions on every leg and maximise the extended information.
- thermal: a campaign's temperatures are not known in advance; it is refused, naming
  what to record instead.

Coordinates: the planner's reduced z (p), then 6 coefficients per term in parameter order
(backlash, compliance); compliance columns are scaled by the candidates' rms force (D-
optimality does not depend on the scale, the exchange's ridge does), and the covariances
are given back in SI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.estimation.problem import linearise
from calib.mechanism.design import N_LEGS
from calib.mechanism.frames import platform_in_tracker
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat
from calib.mechanism.terms import TermSettings, leg_forces, parse_terms
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.planning.candidates import PoseSet
from calib.planning.information import InformationSpace

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
PLANNABLE: tuple[str, ...] = ("backlash", "compliance")
# A leg that moves less than this between consecutive rows may not take up its lost
# motion: 1 mm is 30 times the largest backlash the machines show (30 um).
DEFAULT_MIN_MOVE = 1e-3  # [m]


@dataclass(frozen=True)
class TermPlanOptions:
    """The terms a plan covers.

    Attributes:
        terms: "backlash" and/or "compliance", canonical order (thermal is refused).
        settings: the nominal's T_ref and load (the load: required for compliance).
        payload_levels: fractions of the load's mass the poses are measured at (the plan's
            `mass` column), or () for the load itself at every pose.
        min_move: the least move of a leg between consecutive rows [m] for its direction
            of approach to be the planned one.
    """

    terms: tuple[str, ...] = ()
    settings: TermSettings = field(default_factory=TermSettings)
    payload_levels: tuple[float, ...] = ()
    min_move: float = DEFAULT_MIN_MOVE

    @property
    def size(self) -> int:
        """Term coefficients: 6 per term."""
        return N_LEGS * len(self.terms)

    @property
    def levels(self) -> tuple[float, ...]:
        """The payload fractions a candidate pose is replicated at (one without levels)."""
        return self.payload_levels or (1.0,)

    def masses(self) -> tuple[float, ...] | None:
        """The payload mass [kg] of each level, or None without compliance."""
        if "compliance" not in self.terms or self.settings.load is None:
            return None
        return tuple(level * self.settings.load.mass for level in self.levels)


def term_plan_options(
    terms: str | Sequence[str] | None,
    settings: TermSettings,
    source: str,
    payload_levels: Sequence[float] = (),
    min_move: float = DEFAULT_MIN_MOVE,
) -> TermPlanOptions:
    """The checked options; InputError naming the option (or the nominal `source`) otherwise."""
    names = parse_terms(terms)
    if "thermal" in names:
        raise InputError(
            "--terms thermal: a campaign's temperatures are not known before it is measured, "
            "so a plan cannot weigh the thermal terms; plan with backlash and/or compliance, "
            "and record temp (or temp1..temp6) through a warm-up to identify them"
        )
    levels = tuple(float(v) for v in payload_levels)
    if levels and "compliance" not in names:
        raise InputError("--payload-levels: only with --terms compliance")
    if any(not (math.isfinite(v) and v >= 0) for v in levels) or len(set(levels)) != len(levels):
        raise InputError(
            f"--payload-levels: expected distinct fractions >= 0 of the load, got {levels}"
        )
    if levels and max(levels) == 0:
        raise InputError(
            "--payload-levels: every level is 0 (no payload, no leg force to weigh); "
            "include a level > 0"
        )
    if "compliance" in names and settings.load is None:
        raise InputError(
            f'{source}: --terms compliance needs the nominal\'s "load": {{"mass": kg, '
            '"com": [x, y, z]}: the leg forces of the payload the poses are measured with'
        )
    if "compliance" in names and settings.load is not None and settings.load.mass <= 0:
        raise InputError(f"{source}: field load.mass: --terms compliance needs a payload > 0 kg")
    if not (math.isfinite(min_move) and min_move > 0):
        raise InputError(f"--min-move: expected a length > 0 [m], got {min_move!r}")
    return TermPlanOptions(names, settings, levels, float(min_move))


@dataclass(frozen=True, eq=False)
class TermCandidates:
    """The extended candidates: each candidate pose at each payload level.

    Attributes:
        pose: (N,) index of the candidate pose (level l's copy of pose c is l * n + c).
        mass: (N,) payload mass [kg], or None without compliance.
        legs: (N, 6) nominal leg commands [m]; home: (6,) those at home.
        whitening: (N, 6, 6) L^-1 of each pose's residual covariance [1/m].
        blocks: (N, 6, p + 6c) whitened rows: the planner's z, then the compliance columns.
        scale: (k,) coefficient scale of each term column (1 for backlash, the rms force's
            inverse for compliance) [SI per planner unit].
    """

    pose: IntArray
    mass: Array | None
    legs: Array
    home: Array
    whitening: Array
    blocks: Array
    scale: Array


def whitening(space: InformationSpace, poses: PoseSet) -> Array:
    """L^-1 (n, 6, 6) of the noise-free residual covariance at `poses` (base frame), as
    the pose tracker of `space` measures them (in its own frame with frames)."""
    p, R = poses.positions, poses.rotations
    q = inverse_kinematics(space.design, p, R)
    if space.frames is not None:
        p, R = platform_in_tracker(space.frames, p, R)
    if not isinstance(space.noise, PoseNoise):
        raise InputError("--terms: a pose tracker only (point data do not take terms yet)")
    m = Measurements(p, matrix_to_quat(R), q)
    lin = linearise(space.design, m, 36, space.noise, space.frames)
    out: Array = np.asarray(np.linalg.inv(lin.cholesky), dtype=np.float64)
    return out


def term_candidates(
    space: InformationSpace,
    poses: PoseSet,
    blocks: Array,
    home: tuple[Array, Array],
    options: TermPlanOptions,
) -> TermCandidates:
    """Candidates (n poses, their blocks (n, 6, p)) replicated per payload level."""
    n = len(poses)
    levels = len(options.levels)
    Linv = whitening(space, poses)
    legs = inverse_kinematics(space.design, poses.positions, poses.rotations)
    home_legs = inverse_kinematics(space.design, home[0][None], home[1][None])[0]
    masses = options.masses()
    pose = np.tile(np.arange(n, dtype=np.intp), levels)
    ext = np.tile(blocks, (levels, 1, 1))
    scale = np.ones(options.size)
    mass = None
    if masses is not None and options.settings.load is not None:
        mass = np.repeat(np.asarray(masses, dtype=float), n)
        f = leg_forces(
            space.design, poses.positions[pose], poses.rotations[pose], mass, options.settings.load
        )
        rms = float(np.sqrt(np.mean(f**2))) or 1.0
        scale[-N_LEGS:] = 1.0 / rms
        ext = np.concatenate([ext, Linv[pose] * (f / rms)[:, None, :]], axis=2)
    return TermCandidates(pose, mass, legs[pose], home_legs, Linv[pose], ext, scale)


def with_backlash(blocks: Array, whitening: Array, directions: Array, at: int) -> Array:
    """Blocks (..., K, 6, q + 6) with the backlash columns `L^-1 e_i d_i` inserted at column
    `at`: blocks (..., K, 6, q), whitening L^-1 (..., K, 6, 6), directions d (..., K, 6)."""
    h = whitening * directions[..., None, :]
    out: Array = np.concatenate([blocks[..., :at], h, blocks[..., at:]], axis=-1)
    return out


def move_directions(legs: Array, home: Array) -> tuple[Array, Array]:
    """d (..., K, 6) (+1 outward) of each row's move from the previous row (the first: from
    home (6,)) and the move lengths |dq| (..., K, 6) [m], for legs (..., K, 6) in row order."""
    first = np.broadcast_to(home, legs[..., :1, :].shape)
    step = legs - np.concatenate([first, legs[..., :-1, :]], axis=-2)
    d: Array = np.where(step >= 0, 1.0, -1.0)
    out: Array = np.abs(step)
    return d, out


@dataclass(frozen=True)
class TermFigures:
    """The rms std of each term's six coefficients [SI: m for backlash, m/N compliance]."""

    rms_std: tuple[tuple[str, float], ...]

    def to_dict(self) -> dict[str, float | None]:
        """Per term; inf (singular) becomes None for JSON."""
        return {t: (v if math.isfinite(v) else None) for t, v in self.rms_std}


def term_figures(terms: tuple[str, ...], cov: Array, scale: Array) -> Array:
    """(s, terms) rms std per term from covariances (s, k, k) of the scaled coefficients."""
    var = np.diagonal(cov, axis1=1, axis2=2) * scale[None] ** 2
    out: Array = np.sqrt(var.reshape(var.shape[0], len(terms), N_LEGS).mean(axis=2))
    return out


def figures_of_terms(terms: tuple[str, ...], row: Array) -> TermFigures:
    """TermFigures of one row (terms,) of `term_figures`."""
    return TermFigures(tuple((t, float(v)) for t, v in zip(terms, row, strict=True)))
