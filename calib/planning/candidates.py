"""Candidate poses for calibration planning: a box about home, within stroke and conditioning.

The box (DESIGN.md, implementation notes, pose planning): with home `(p_h, R_h)` =
`calib.mechanism.fk.home_pose` (all legs at mid-stroke), a pose `(p, R)` is in the box when
each of `p - p_h` is within +-translation [m] and each component of the rotation vector of
`R R_h^T` is within +-rotation [rad]. A pose is *feasible* when every nominal leg command
lies inside the stroke shrunk by a margin at both ends, and the scaled condition number of J_x
(`calib.mechanism.fk.condition_numbers`) is at most a limit: near-singular poses amplify the
tracker noise into the leg residuals unevenly and are hard to reach accurately.

Poses are drawn in the box and kept when feasible (rejection sampling). Uniform draws
give uniform random sets from the feasible part of the box (the baseline plans are
compared with); face draws put box coordinates on the box's faces (candidates only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError, WorkspaceError
from calib.mechanism.chains import fk as chain_fk
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.fk import condition_numbers, home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_rotvec, rotvec_to_matrix

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Rotation-vector components within +-pi/sqrt(3) keep the vector shorter than pi, where
# it is unique: beyond, two box coordinates would name one rotation.
MAX_BOX_ROTATION = math.pi / math.sqrt(3.0)  # [rad]
DEFAULT_STROKE_MARGIN = 0.05  # fraction of the stroke length kept free at each end
# Inside a hexapod's useful workspace the scaled 1-norm condition number of J_x is 10..50
# (calib.mechanism.fk); 100 admits all of it and excludes the approach to singularities.
DEFAULT_MAX_CONDITION = 100.0
# Half the candidates have each box coordinate, with probability 1/2, on one of its two
# faces: D- and A-optimal sets sit where large rotations and translations combine at the
# edge of the feasible box, which uniform draws rarely reach (on the default design, K =
# 30, they improve the rms parameter std of the D-optimal set 1.3 times).
FACE_FRACTION = 0.5
FACE_PROBABILITY = 0.5
# Face draws are accepted less often (7 % on the default design's +-80 mm, +-0.2 rad box);
# beyond this many per pose the rest are uniform draws.
_FACE_DRAWS = 50
# Rejection sampling gives up after this many draws per requested pose: the box is then
# mostly outside the stroke, which is a mistake in the box, not bad luck.
_MAX_DRAWS_PER_POSE = 200


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{name}: expected a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name}: must be a finite number > 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class PoseBox:
    """The planning box about home.

    Attributes:
        translation: half-width of each of x, y, z about the home position [m].
        rotation: half-width of each rotation-vector component of R R_home^T [rad],
            below MAX_BOX_ROTATION.
    """

    translation: float = 0.05
    rotation: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "translation", _positive("translation", self.translation))
        rot = _positive("rotation", self.rotation)
        if rot >= MAX_BOX_ROTATION:
            raise InputError(
                f"rotation: {rot!r} rad must be below {MAX_BOX_ROTATION:.4f} rad (pi/sqrt(3), "
                "where rotation vectors stop being unique)"
            )
        object.__setattr__(self, "rotation", rot)

    def describe(self) -> str:
        """One line in report units."""
        return f"translation +-{self.translation * 1e3:.4g} mm, rotation +-{self.rotation:.4g} rad"


@dataclass(frozen=True)
class CandidateLimits:
    """What makes a pose feasible.

    Attributes:
        stroke_margin: fraction (0 <= f < 0.5) of the stroke length kept free at each end.
        max_condition: upper limit (>= 1) of the scaled condition number of J_x.
    """

    stroke_margin: float = DEFAULT_STROKE_MARGIN
    max_condition: float = DEFAULT_MAX_CONDITION

    def __post_init__(self) -> None:
        m = self.stroke_margin
        if isinstance(m, bool) or not isinstance(m, int | float) or not 0 <= m < 0.5:
            raise InputError(f"stroke margin: expected a fraction in [0, 0.5), got {m!r}")
        c = self.max_condition
        if isinstance(c, bool) or not isinstance(c, int | float) or not (1 <= c < math.inf):
            raise InputError(f"condition limit: expected a finite number >= 1, got {c!r}")
        object.__setattr__(self, "stroke_margin", float(m))
        object.__setattr__(self, "max_condition", float(c))

    def describe(self) -> str:
        return (
            f"stroke margin {self.stroke_margin:.3g} of the stroke at each end, "
            f"cond(J_x) <= {self.max_condition:.4g}"
        )


@dataclass(frozen=True, eq=False)
class PoseSet:
    """Platform poses in the base frame.

    Attributes:
        positions: (n, 3) platform origin [m].
        rotations: (n, 3, 3) platform axes in base axes.
    """

    positions: Array
    rotations: Array

    def __post_init__(self) -> None:
        p = np.array(self.positions, dtype=float)
        R = np.array(self.rotations, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or R.shape != (p.shape[0], 3, 3):
            raise InputError(f"poses: expected (n, 3) and (n, 3, 3), got {p.shape} and {R.shape}")
        p.setflags(write=False)
        R.setflags(write=False)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "rotations", R)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def subset(self, rows: ArrayLike) -> PoseSet:
        """The poses at the given indices (k,)."""
        idx = np.asarray(rows, dtype=np.intp)
        return PoseSet(self.positions[idx], self.rotations[idx])


def box_coordinates(home: tuple[Array, Array], poses: PoseSet) -> Array:
    """(n, 6): p - p_home [m] and the rotation vector of R R_home^T [rad]."""
    p_h, R_h = home
    dR = poses.rotations @ R_h.T
    return np.concatenate([poses.positions - p_h, matrix_to_rotvec(dR)], axis=1)


def in_box(
    home: tuple[Array, Array], box: PoseBox, poses: PoseSet, slack: float = 1e-9
) -> BoolArray:
    """(n,) True where the pose is inside the box (to `slack` times the half-widths)."""
    c = np.abs(box_coordinates(home, poses))
    out: BoolArray = np.all(c[:, :3] <= box.translation * (1 + slack), axis=1) & np.all(
        c[:, 3:] <= box.rotation * (1 + slack), axis=1
    )
    return out


Machine = Design | ChainSet  # a UPS design, or any chain kind's chain set


def machine_home(design: Machine) -> tuple[Array, Array]:
    """Home (3,), (3, 3): every actuator at mid-stroke, for a UPS design or chain set."""
    return home_pose(design) if isinstance(design, Design) else chain_fk.home_pose(design)


def machine_geometry(design: Machine) -> Design | PusDesign | RssDesign:
    """The geometry a plan is written for (calib.files.plan_csv): the UPS design, or the
    chain set's."""
    return design if isinstance(design, Design) else design.design


def feasible(design: Machine, poses: PoseSet, limits: CandidateLimits) -> BoolArray:
    """(n,) True where the actuators are inside the stroke less its margins and the pose
    Jacobian's condition number is low (J_x for UPS, dr/dx of a chain set: the same scaled
    measure, calib.mechanism.chains.fk.condition_numbers)."""
    p, R = poses.positions, poses.rotations
    if isinstance(design, Design):
        q = inverse_kinematics(design, p, R)
    else:
        q = design.inverse_kinematics(p, R, strict=False)
    ok: BoolArray = np.all(np.isfinite(q), axis=1)
    if design.stroke is not None:
        lo, hi = design.stroke
        margin = limits.stroke_margin * (hi - lo)
        ok &= np.all((q >= lo + margin) & (q <= hi - margin), axis=1)
    if isinstance(design, Design):
        cond = condition_numbers(design, p, R)
    else:
        cond = np.full(len(poses), np.inf)
        if np.any(ok):
            cond[ok] = chain_fk.condition_numbers(design, p[ok], R[ok], q[ok])
    ok &= cond <= limits.max_condition
    return ok


def _draw(
    design: Machine,
    box: PoseBox,
    limits: CandidateLimits,
    count: int,
    rng: np.random.Generator,
    home: tuple[Array, Array],
    faces: float,
    budget: int,
) -> tuple[PoseSet, int]:
    """Up to `count` feasible poses of at most `budget` draws, and the draws used.

    Per batch: box coordinates u (m, 6) uniform in [-1, 1]; with `faces` > 0, then a
    mask (m, 6) of uniform numbers below `faces` sets those coordinates to sign(u).
    """
    p_h, R_h = home
    half = np.array([box.translation] * 3 + [box.rotation] * 3)
    kept_p: list[Array] = []
    kept_R: list[Array] = []
    kept, drawn = 0, 0
    batch = max(64, 2 * count)
    while kept < count and drawn < budget:
        u = rng.uniform(-1.0, 1.0, (batch, 6))
        if faces > 0:
            push = rng.random((batch, 6)) < faces
            u[push] = np.sign(u[push])
        u *= half
        p = p_h + u[:, :3]
        R = rotvec_to_matrix(u[:, 3:]) @ R_h
        ok = feasible(design, PoseSet(p, R), limits)
        kept_p.append(p[ok])
        kept_R.append(R[ok])
        kept += int(ok.sum())
        drawn += batch
        # Size the next batch from the acceptance seen so far, to finish in one more draw.
        rate = max(kept / drawn, 1.0 / _MAX_DRAWS_PER_POSE)
        batch = int(min(max(64, 1.2 * (count - kept) / rate), 1_000_000))
    if not kept_p:
        return PoseSet(np.zeros((0, 3)), np.zeros((0, 3, 3))), drawn
    poses = PoseSet(np.concatenate(kept_p)[:count], np.concatenate(kept_R)[:count])
    return poses, drawn


def sample_box(
    design: Machine,
    box: PoseBox,
    limits: CandidateLimits,
    count: int,
    rng: np.random.Generator,
    home: tuple[Array, Array] | None = None,
) -> PoseSet:
    """`count` feasible poses drawn uniformly in the box (rejection sampling).

    Draws box coordinates (m, 6) uniform in [-1, 1] from `rng` per batch (positions,
    then rotation vectors, scaled by the half-widths). Raises WorkspaceError when too
    few draws are feasible (the box reaches far outside the stroke or into singular
    poses).
    """
    if count < 1:
        raise InputError(f"pose count: must be >= 1, got {count}")
    home = machine_home(design) if home is None else home
    budget = _MAX_DRAWS_PER_POSE * count
    poses, drawn = _draw(design, box, limits, count, rng, home, 0.0, budget)
    if len(poses) < count:
        raise WorkspaceError(
            f"box {box.describe()}: only {len(poses)} of {drawn} poses drawn in it are "
            f"feasible ({limits.describe()}); reduce --translation or --rotation"
        )
    return poses


@dataclass(frozen=True, eq=False)
class Candidates:
    """The planner's candidate poses.

    Attributes:
        poses: all candidates; the first `uniform` are uniform in the feasible box (a
            random subset of them is a random pose set from the box), the others have
            box coordinates on the faces (FACE_PROBABILITY).
        uniform: how many are uniform.
    """

    poses: PoseSet
    uniform: int


def sample_candidates(
    design: Machine,
    box: PoseBox,
    limits: CandidateLimits,
    count: int,
    rng: np.random.Generator,
    home: tuple[Array, Array] | None = None,
) -> Candidates:
    """`count` candidates: (1 - FACE_FRACTION) uniform draws, then face draws.

    Face draws that the stroke rejects too often (a box much larger than the stroke)
    are made up by further uniform draws, so the count is always reached.
    """
    home = machine_home(design) if home is None else home
    n_face = round(FACE_FRACTION * count)
    uniform = sample_box(design, box, limits, count - n_face, rng, home)
    face, _ = _draw(design, box, limits, n_face, rng, home, FACE_PROBABILITY, _FACE_DRAWS * n_face)
    parts = [uniform]
    if len(face) < n_face:
        parts.append(sample_box(design, box, limits, n_face - len(face), rng, home))
    parts.append(face)
    poses = PoseSet(
        np.concatenate([q.positions for q in parts]), np.concatenate([q.rotations for q in parts])
    )
    return Candidates(poses, count - len(face))
