"""A 6-PUS machine: carriages on fixed rails, fixed-length rods to the platform.

    |p + R a_i - b_i - s_i q_i e_i| = l_i

b_i the carriage's joint centre at q_i = 0 (base frame), e_i the unit rail direction,
l_i the rod length, s_i the drive scale, q_i the carriage travel commanded and read [m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.mechanism.chains.checks import positive_lengths, stroke_pair, unit_vectors
from calib.mechanism.design import (
    N_LEGS,
    check_distinct,
    checked_array,
    checked_scales,
    hexapod_design,
)

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PusDesign:
    """A 6-PUS geometry, validated on construction (arrays are read-only copies).

    Attributes:
        rail_origins: (6, 3) b_i, carriage joint centres at q = 0, base frame [m].
        rail_directions: (6, 3) unit rail directions e_i (positive q along e_i).
        rod_lengths: (6,) l_i [m], > 0.
        platform_joints: (6, 3) a_i, platform frame [m].
        scales: (6,) drive scales s_i [-] (default 1).
        stroke: (q_min, q_max) carriage travel limits [m], or None.
    """

    rail_origins: Array
    rail_directions: Array
    rod_lengths: Array
    platform_joints: Array
    scales: Array = field(default_factory=lambda: np.ones(N_LEGS))
    stroke: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        b = checked_array("rail_origins", self.rail_origins, (N_LEGS, 3))
        a = checked_array("platform_joints", self.platform_joints, (N_LEGS, 3))
        check_distinct("rail_origins", b)
        check_distinct("platform_joints", a)
        s = checked_scales("scales", self.scales)
        object.__setattr__(self, "rail_origins", b)
        object.__setattr__(
            self, "rail_directions", unit_vectors("rail_directions", self.rail_directions)
        )
        object.__setattr__(self, "rod_lengths", positive_lengths("rod_lengths", self.rod_lengths))
        object.__setattr__(self, "platform_joints", a)
        object.__setattr__(self, "scales", s)
        object.__setattr__(self, "stroke", stroke_pair(self.stroke))


def pus_design(
    base_radius: float = 0.5,
    platform_radius: float = 0.3,
    home_height: float = 0.6,
    stroke_length: float = 0.2,
    rail_tilt: float = 15.0,
) -> PusDesign:
    """A symmetric 6-PUS machine with the joint layout of calib.mechanism.design.hexapod_design.

    Rails start at the base joints of the UPS layout (`base_radius` [m]) and rise, tilted
    `rail_tilt` [deg] from vertical towards the base centre; home (platform origin
    `home_height` [m] above the base origin, no rotation) is at mid-stroke of a
    `stroke_length` [m] stroke starting at q = 0, which fixes the rod lengths.
    """
    layout = hexapod_design(base_radius, platform_radius, 20.0, 20.0, home_height, home_height)
    b = np.array(layout.base_joints)
    inward = -b / np.linalg.norm(b, axis=1)[:, None]
    tilt = np.deg2rad(rail_tilt)
    e = np.sin(tilt) * inward + np.cos(tilt) * np.array([0.0, 0.0, 1.0])
    carriage = b + 0.5 * stroke_length * e
    rods = np.array([0.0, 0.0, home_height]) + layout.platform_joints - carriage
    return PusDesign(
        b, e, np.linalg.norm(rods, axis=1), layout.platform_joints, stroke=(0.0, stroke_length)
    )


def default_pus_design() -> PusDesign:
    """The reference PUS machine: the reference UPS machine's joint layout, rails tilted 15 deg."""
    return pus_design()
