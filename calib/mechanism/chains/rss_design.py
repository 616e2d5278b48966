"""A 6-RSS machine: rotary cranks turned by motors, fixed-length rods to the platform.

    c_i = b_i + r_i (cos phi u_i + sin phi v_i),  phi = q_i + phi0_i,  |p + R a_i - c_i| = l_i

b_i the centre of the crank tip's circle (base frame), w_i the unit motor axis (positive
q_i turns right-handed about it), u_i the unit projection of the fixed crank reference
k_i onto the plane normal to w_i, v_i = w_i x u_i; r_i the crank length, phi0_i the crank
offset [rad], l_i the rod length, q_i the motor angle commanded and read [rad].
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import DesignError
from calib.mechanism.chains.checks import normalised, positive_lengths, stroke_pair, unit_vectors
from calib.mechanism.design import N_LEGS, check_distinct, checked_array, hexapod_design
from calib.mechanism.ik import cross3, vector_norms

Array = NDArray[np.float64]
# A crank reference within this angle [rad] of its motor axis has no stable projection.
_MIN_REFERENCE_ANGLE = 1e-3


def crank_basis(axes: Array, references: Array) -> tuple[Array, Array]:
    """u_i, v_i (6, 3): the references (6, 3) projected normal to the unit axes (6, 3)."""
    m = references - np.einsum("ik,ik->i", references, axes)[:, None] * axes
    u = m / vector_norms(m)[:, None]
    return u, cross3(axes, u)


_PARAMETER_FIELDS = (
    "motor_centres", "motor_axes", "crank_lengths", "crank_offsets", "rod_lengths",
    "platform_joints",
)  # fmt: skip


def _check_references(axes: Array, references: Array) -> None:
    """DesignError naming the first leg whose crank reference (6, 3) is zero or within
    _MIN_REFERENCE_ANGLE of its unit motor axis (6, 3)."""
    norms = vector_norms(references)
    sine = vector_norms(cross3(axes, references)) / np.where(norms > 0, norms, 1.0)
    if not (sine > _MIN_REFERENCE_ANGLE).all():
        i = int(np.argmin(sine > _MIN_REFERENCE_ANGLE))
        raise DesignError(f"crank_references: leg {i + 1} is zero or along its motor axis")


@dataclass(frozen=True, eq=False)
class RssDesign:
    """A 6-RSS geometry, validated on construction (arrays are read-only copies).

    Attributes:
        motor_centres: (6, 3) b_i, centres of the crank tips' circles, base frame [m].
        motor_axes: (6, 3) unit motor axes w_i.
        crank_references: (6, 3) fixed directions k_i defining phi = 0 (not along w_i).
        crank_lengths: (6,) r_i [m], > 0.
        crank_offsets: (6,) phi0_i [rad].
        rod_lengths: (6,) l_i [m], > 0.
        platform_joints: (6, 3) a_i, platform frame [m].
        stroke: (q_min, q_max) motor angle limits [rad] (narrower than 2 pi), or None.
    """

    motor_centres: Array
    motor_axes: Array
    crank_references: Array
    crank_lengths: Array
    crank_offsets: Array
    rod_lengths: Array
    platform_joints: Array
    stroke: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        b = checked_array("motor_centres", self.motor_centres, (N_LEGS, 3))
        a = checked_array("platform_joints", self.platform_joints, (N_LEGS, 3))
        check_distinct("motor_centres", b)
        check_distinct("platform_joints", a)
        w = unit_vectors("motor_axes", self.motor_axes)
        k = checked_array("crank_references", self.crank_references, (N_LEGS, 3))
        _check_references(w, k)
        for name, value in (
            ("motor_centres", b),
            ("motor_axes", w),
            ("crank_references", k),
            ("crank_lengths", positive_lengths("crank_lengths", self.crank_lengths)),
            ("crank_offsets", checked_array("crank_offsets", self.crank_offsets, (N_LEGS,))),
            ("rod_lengths", positive_lengths("rod_lengths", self.rod_lengths)),
            ("platform_joints", a),
            ("stroke", stroke_pair(self.stroke, 2.0 * math.pi)),
        ):
            object.__setattr__(self, name, value)

    def stepped(
        self,
        motor_centres: Array,
        motor_axes: Array,
        crank_lengths: Array,
        crank_offsets: Array,
        rod_lengths: Array,
        platform_joints: Array,
    ) -> RssDesign:
        """This design at new parameter values, as RssChains.with_theta makes them: float
        arrays of the fields' shapes, read-only, unit axes (from their chart; normalised
        as construction does). Checked for what new values can break (finite, positive
        lengths, distinct joints, references off the axes), without construction's copies
        and shape checks; any failure is construction's DesignError."""
        values = (motor_centres, normalised(motor_axes), crank_lengths, crank_offsets,
                  rod_lengths, platform_joints)  # fmt: skip
        finite = np.isfinite(np.concatenate([x.reshape(-1) for x in values])).all()
        if not (finite and (crank_lengths > 0).all() and (rod_lengths > 0).all()):
            return RssDesign(
                motor_centres, motor_axes, self.crank_references, crank_lengths, crank_offsets,
                rod_lengths, platform_joints, self.stroke,
            )  # fmt: skip
        check_distinct("motor_centres", motor_centres)
        check_distinct("platform_joints", platform_joints)
        _check_references(values[1], self.crank_references)
        out = copy.copy(self)  # every other field (references, stroke) kept as validated
        for name, value in zip(_PARAMETER_FIELDS, values, strict=True):
            object.__setattr__(out, name, value)
        return out

    def crank_basis(self) -> tuple[Array, Array]:
        """u_i, v_i (6, 3): phi = 0 and phi = pi / 2 directions of the cranks."""
        return crank_basis(self.motor_axes, self.crank_references)


def rss_design(
    base_radius: float = 0.5,
    platform_radius: float = 0.3,
    home_height: float = 0.6,
    crank_length: float = 0.15,
    stroke: float = 0.8,
) -> RssDesign:
    """A symmetric 6-RSS machine with the joint layout of calib.mechanism.design.hexapod_design.

    Motors at the UPS layout's base joints (`base_radius` [m]), axes horizontal and
    tangent to the base circle (mirrored within a pair), cranks of `crank_length` [m]
    pointing radially outward at phi = 0 (crank references radial, offsets 0); home
    (platform origin `home_height` [m] above the base origin, no rotation) at q = 0,
    which fixes the rod lengths; stroke [-stroke, stroke] [rad].
    """
    layout = hexapod_design(base_radius, platform_radius, 20.0, 20.0, home_height, home_height)
    b = np.array(layout.base_joints)
    radial = b / np.linalg.norm(b, axis=1)[:, None]
    tangent = np.stack([-radial[:, 1], radial[:, 0], np.zeros(N_LEGS)], axis=1)
    w = tangent * np.array([1.0, -1.0] * 3)[:, None]
    tips = b + crank_length * radial
    rods = np.array([0.0, 0.0, home_height]) + layout.platform_joints - tips
    return RssDesign(
        b,
        w,
        radial,
        np.full(N_LEGS, crank_length),
        np.zeros(N_LEGS),
        np.linalg.norm(rods, axis=1),
        layout.platform_joints,
        (-stroke, stroke),
    )
