"""The "real" platform: a nominal design and the hidden truth drawn from seeds.

The truth is the true design (joint centres, leg offsets, leg scales), when the tracker
measures in its own frame the two measuring frames (where the tracker stands in the room
and where its target sits on the platform), and for a point tracker the positions of its
reflectors on the platform (the user knows them only to a few mm: their nominal positions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.files.fields import require_nonnegative, require_positive_int
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import quat_to_matrix

Array = NDArray[np.float64]
# Beyond this std a draw reaches the 0.5..2 scale range Design accepts within 5 sigma:
# such a "scale" is a unit or sign mistake, not a drive error (a real one was 6 % off).
MAX_SCALE_SIGMA = 0.1


@dataclass(frozen=True)
class HiddenErrors:
    """Manufacturing errors of the real machine (normal, independent per coordinate).

    Attributes:
        joint_sigma: std of each joint-centre coordinate a_i, b_i [m].
        offset_sigma: std of each leg offset L0_i [m].
        scale_sigma: std of each leg scale error s_i - 1 [-] (<= MAX_SCALE_SIGMA).
    """

    joint_sigma: float = 1e-3
    offset_sigma: float = 0.0
    scale_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ("joint_sigma", "offset_sigma", "scale_sigma"):
            require_nonnegative("HiddenErrors", name, getattr(self, name))
        if self.scale_sigma > MAX_SCALE_SIGMA:
            raise InputError(
                f"HiddenErrors.scale_sigma: at most {MAX_SCALE_SIGMA:g} (a leg scale is a "
                f"drive error near 1), got {self.scale_sigma!r}"
            )

    def draw(self, nominal: Design, rng: np.random.Generator) -> Design:
        """A true design: nominal plus errors (a (6, 3), b (6, 3), L0 (6,), s (6,) in order).

        The scales are drawn last, so a seed gives the same joints and offsets whatever
        scale_sigma is (and as before scales existed).
        """
        da = rng.normal(0.0, self.joint_sigma, (N_LEGS, 3))
        db = rng.normal(0.0, self.joint_sigma, (N_LEGS, 3))
        dL0 = rng.normal(0.0, self.offset_sigma, N_LEGS)
        ds = rng.normal(0.0, self.scale_sigma, N_LEGS)
        return Design(
            nominal.base_joints + db,
            nominal.platform_joints + da,
            nominal.leg_offsets + dL0,
            nominal.stroke,
            nominal.leg_scales + ds,
        )


def random_rotation(rng: np.random.Generator) -> Array:
    """A rotation (3, 3) uniform over SO(3) (a normalised 4D normal is a uniform quaternion)."""
    return quat_to_matrix(rng.normal(0.0, 1.0, 4))


@dataclass(frozen=True)
class HiddenFrames:
    """Where the tracker stands and where its target sits: the placement the bench draws.

    The tracker stands `distance` from the base centre horizontally, at any azimuth, its
    origin `height` above the base plane (floor to ceiling of a room), in any orientation
    (upside down included: a tracker's frame is what its maker chose). The target frame
    sits on the platform within the platform's joint radius, up to `marker_height` above
    the platform plane, in any orientation.

    Attributes:
        distance: (min, max) horizontal distance [m].
        height: (min, max) height of the tracker origin [m].
        marker_height: largest height of the target above the platform plane [m].
    """

    distance: tuple[float, float] = (1.5, 4.0)
    height: tuple[float, float] = (-0.5, 2.5)
    marker_height: float = 0.1

    def __post_init__(self) -> None:
        for name in ("distance", "height"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InputError(f"HiddenFrames.{name}: expected finite min <= max, got {lo}, {hi}")
        if self.distance[0] < 0:
            raise InputError(f"HiddenFrames.distance: must be >= 0, got {self.distance}")
        require_nonnegative("HiddenFrames", "marker_height", self.marker_height)

    def draw(self, nominal: Design | PusDesign | RssDesign, rng: np.random.Generator) -> Frames:
        """base_in_tracker and marker_in_platform (draw order: tracker place, its rotation,
        marker place, its rotation)."""
        r = rng.uniform(*self.distance)
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        z = rng.uniform(*self.height)
        stand = Transform(
            np.array([r * math.cos(azimuth), r * math.sin(azimuth), z]), random_rotation(rng)
        )
        radius = float(np.max(np.linalg.norm(nominal.platform_joints[:, :2], axis=1)))
        # sqrt: uniform over the disc's area, not crowded at its centre.
        rho = radius * math.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * math.pi)
        h = rng.uniform(0.0, self.marker_height)
        marker = Transform(
            np.array([rho * math.cos(phi), rho * math.sin(phi), h]), random_rotation(rng)
        )
        return Frames(stand.inverse(), marker)


@dataclass(frozen=True, eq=False)
class PointTargets:
    """The point tracker's reflectors, platform frame.

    Attributes:
        true: (m, 3) where they are [m] (hidden). nominal: (m, 3) where the user believes
            they are [m] (the `targets` of the nominal geometry JSON).
    """

    true: Array
    nominal: Array

    def __post_init__(self) -> None:
        for name in ("true", "nominal"):
            c = np.array(getattr(self, name), dtype=float)
            if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 1 or not np.all(np.isfinite(c)):
                raise InputError(f"PointTargets.{name}: expected finite (m>0, 3), got {c.shape}")
            c.setflags(write=False)
            object.__setattr__(self, name, c)
        if self.true.shape != self.nominal.shape:
            raise InputError(
                f"PointTargets: {self.true.shape[0]} true but {self.nominal.shape[0]} nominal"
            )

    @property
    def count(self) -> int:
        return int(self.true.shape[0])


@dataclass(frozen=True)
class HiddenTargets:
    """Where reflectors sit on the platform, and how well the user knows it.

    Each sits within the platform's joint radius (uniform over the disc), up to
    `height_fraction` of that radius above the platform plane; its nominal position is
    the true one plus a normal error of `nominal_sigma` per coordinate (a drawing or a
    rough measurement of a reflector nest).

    Attributes:
        count: reflectors m (>= 1). height_fraction: [-]. nominal_sigma: [m].
    """

    count: int = 1
    height_fraction: float = 0.5
    nominal_sigma: float = 3e-3

    def __post_init__(self) -> None:
        require_positive_int("HiddenTargets", "count", self.count)
        require_nonnegative("HiddenTargets", "height_fraction", self.height_fraction)
        require_nonnegative("HiddenTargets", "nominal_sigma", self.nominal_sigma)

    def draw(
        self, nominal: Design | PusDesign | RssDesign, rng: np.random.Generator
    ) -> PointTargets:
        """True and nominal targets (draw order: radii (m,), azimuths (m,), heights (m,),
        nominal errors (m, 3))."""
        m = self.count
        radius = float(np.max(np.linalg.norm(nominal.platform_joints[:, :2], axis=1)))
        # sqrt: uniform over the disc's area, as the pose tracker's target (HiddenFrames).
        rho = radius * np.sqrt(rng.uniform(size=m))
        phi = rng.uniform(0.0, 2.0 * math.pi, m)
        h = rng.uniform(0.0, self.height_fraction * radius, m)
        true = np.stack([rho * np.cos(phi), rho * np.sin(phi), h], axis=1)
        return PointTargets(true, true + rng.normal(0.0, self.nominal_sigma, (m, 3)))


@dataclass(frozen=True, eq=False)
class RealPlatform:
    """A machine as built: the nominal design and its hidden truth (only the bench sees it).

    Attributes:
        nominal: the design the controller believes.
        true: the design the simulation is built from.
        seed: seed of the draw (None when `true` was given directly).
        errors: the error model of the draw (None when `true` was given directly).
        frames: the true measuring frames when the tracker measures in its own frame;
            None: it measures the platform frame in the base frame.
        targets: the point tracker's reflectors (true and nominal), None without one.
    """

    nominal: Design
    true: Design
    seed: int | None = None
    errors: HiddenErrors | None = None
    frames: Frames | None = None
    targets: PointTargets | None = None

    @classmethod
    def from_seed(
        cls,
        nominal: Design,
        seed: int,
        errors: HiddenErrors | None = None,
        frames: Frames | None = None,
        targets: PointTargets | None = None,
    ) -> RealPlatform:
        """Draw the true design from `seed` with `errors` (default HiddenErrors())."""
        model = HiddenErrors() if errors is None else errors
        true = model.draw(nominal, np.random.default_rng(seed))
        return cls(nominal, true, seed, model, frames, targets)

    @classmethod
    def perfect(cls, design: Design) -> RealPlatform:
        """A machine built exactly to its design."""
        return cls(design, design)
