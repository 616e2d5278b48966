"""How big the model's parts are: the design's size, the platform plate and what is drawn.

The drawn sizes (leg capsules, plates, sites) were chosen on the reference design (base
radius 0.5 m) and scale with the base radius, so a 50 mm hexapod is not hidden in 2 cm
capsules nor a 3 m one drawn with threads. They are visual only (massless geoms, contacts
off): the dynamics never see them. The platform plate carries the platform's mass, so its
size sets the platform inertia (mjcf.servo) and is kept as it was for the reference and
larger designs.
"""

from __future__ import annotations

import numpy as np

from calib.mechanism.design import Design
from mjcf.home import home_state

REFERENCE_BASE_RADIUS = 0.5  # [m] the design the drawn sizes below were chosen on
CYLINDER_RADIUS = 0.02  # [m] leg cylinder capsule, at the reference size
ROD_RADIUS = 0.012  # [m] leg rod capsule
SITE_SIZE = 0.005  # [m] joint and target sites
TRACKER_SITE_SIZE = 0.03  # [m] where the tracker stands
BASE_PLATE_HALF = 0.01  # [m] base plate half thickness, its top at the lowest base joint


def base_radius(design: Design) -> float:
    """The largest horizontal distance of a base joint from the base origin [m]."""
    return float(np.max(np.linalg.norm(design.base_joints[:, :2], axis=1)))


def drawing_scale(design: Design) -> float:
    """Drawn sizes over the reference ones: the base radius over 0.5 m, to 3 digits (so
    the reference design is drawn with the reference numbers, not 0.9999999999999999 of
    them)."""
    return float(f"{base_radius(design) / REFERENCE_BASE_RADIUS:.3g}")


def base_plate_half(design: Design) -> float:
    """Half thickness of the base plate [m] (drawn; its top is the lowest base joint)."""
    return BASE_PLATE_HALF * drawing_scale(design)


def platform_plate_size(design: Design) -> tuple[float, float]:
    """Radius and half-height [m] of the platform plate, the body that carries its mass.

    1 cm half-height, or a 33rd of the radius on a platform smaller than the reference
    one (a 1 cm slab on a 16 mm platform would be a block, not a plate).
    """
    radius = 1.1 * float(np.max(np.linalg.norm(design.platform_joints[:, :2], axis=1)))
    return radius, min(0.01, radius / 33.0)


def design_size(design: Design) -> float:
    """The model's size [m]: the largest distance of a base joint or the platform from the
    base origin (the scale of its lengths, and of the scene)."""
    p, _, _ = home_state(design)
    reach = np.linalg.norm(design.base_joints, axis=1).max()
    return float(max(reach, np.linalg.norm(p)))
