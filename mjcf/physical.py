"""The physical machine behind a design with leg scales: slide travel and leg lengths.

A leg's length is `L_i = L0_i + s_i q_i` with q_i what the controller commands and the
encoder reads, and s_i the leg scale (drive pitch, counts-to-metres). The physical slide
of leg i travels `x_i = s_i q_i`. These helpers compute the truth's kinematics from leg
lengths directly (the physical design, all scales 1, driven by x), so the bench's truth
never depends on how (or whether) a kinematics routine handles scales.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism.design import Design
from calib.mechanism.fk import FKResult, forward_kinematics
from calib.mechanism.ik import leg_lengths

Array = NDArray[np.float64]


def physical_design(design: Design) -> Design:
    """The same joints and offsets with unit scales: its displacements are slide travels x."""
    return Design(design.base_joints, design.platform_joints, design.leg_offsets, design.stroke)


def slide_travel(design: Design, q: ArrayLike) -> Array:
    """Physical slide travel x = s q (n, 6) [m] of displacements q (n, 6) [m]."""
    out: Array = np.asarray(q, dtype=float) * design.leg_scales
    return out


def true_displacements(design: Design, p: ArrayLike, R: ArrayLike) -> Array:
    """Displacements q = (|l_i| - L0_i) / s_i (n, 6) [m] that put the platform at (p, R).

    p (n, 3) [m], R (n, 3, 3).
    """
    out: Array = (leg_lengths(design, p, R) - design.leg_offsets) / design.leg_scales
    return out


def true_poses(
    design: Design, q: ArrayLike, p0: ArrayLike | None = None, R0: ArrayLike | None = None
) -> FKResult:
    """Forward kinematics (poses (n, 3), (n, 3, 3)) of displacements q (n, 6), L = L0 + s q."""
    return forward_kinematics(physical_design(design), slide_travel(design, q), p0, R0)
