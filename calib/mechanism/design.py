"""The hexapod's geometric parameters and their vectors in the paper's order.

Leg `i` runs from its U-joint centre `b_i` (base frame) to its S-joint centre `a_i`
(platform frame); its length is `L_i = L0_i + s_i q_i` with `q_i` the drive displacement
(what is commanded and read) and `s_i` the leg scale (drive pitch or encoder
counts-to-metres error, nominally 1).

    theta    = [a_1 b_1 a_2 b_2 ... a_6 b_6]   (36,) chain by chain, x y z each
    theta_42 = theta followed by [L0_1 .. L0_6] (42,)
    theta_48 = theta_42 followed by [s_1 .. s_6] (48,)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import DesignError

Array = NDArray[np.float64]
Model = Literal[36, 42, 48]
N_LEGS = 6
MODELS: tuple[int, ...] = (36, 42, 48)
# Parameters per chain: a_i, b_i (6), then L0_i (7), then s_i (8).
CHAIN_SIZE: dict[int, int] = {36: 6, 42: 7, 48: 8}
# A leg scale is a pitch or counts-to-metres factor near 1; outside this range it is a
# unit or sign mistake (a mm encoder read as m is 1e-3, a reversed one -1).
_SCALE_RANGE = (0.5, 2.0)

# Joints closer than this are "coincident": far below any machining tolerance, far above
# round-off for metre-scale and millimetre-scale machines alike.
_MIN_JOINT_SEPARATION = 1e-9  # [m]


def _vectors(name: str, value: ArrayLike, shape: tuple[int, ...]) -> Array:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name}: not an array of numbers ({exc})") from None
    if arr.shape != shape:
        raise DesignError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():  # the index only on failure: designs are built per step
        bad = np.argwhere(~np.isfinite(arr))
        raise DesignError(f"{name}: non-finite value at index {tuple(int(i) for i in bad[0])}")
    arr.setflags(write=False)
    return arr


def checked_array(name: str, value: ArrayLike, shape: tuple[int, ...]) -> Array:
    """`value` as a read-only finite float array of `shape`; DesignError naming `name`."""
    return _vectors(name, value, shape)


def checked_scales(name: str, value: ArrayLike) -> Array:
    """(6,) drive scales within _SCALE_RANGE, read-only; DesignError naming `name` and leg."""
    scales = _vectors(name, value, (N_LEGS,))
    inside = (scales >= _SCALE_RANGE[0]) & (scales <= _SCALE_RANGE[1])
    if not inside.all():
        i = int(np.argmin(inside))
        raise DesignError(
            f"{name}: leg {i + 1} has scale {float(scales[i])!r}, outside "
            f"{_SCALE_RANGE[0]}..{_SCALE_RANGE[1]} (a unit or sign mistake?)"
        )
    return scales


def check_distinct(name: str, joints: Array) -> None:
    """DesignError naming `name` and the first pair of coincident joints (6, 3) [m]."""
    _check_distinct(name, joints)


def _check_distinct(name: str, joints: Array) -> None:
    d = joints[:, None, :] - joints[None, :, :]
    near = np.einsum("ijk,ijk->ij", d, d) < _MIN_JOINT_SEPARATION**2
    if np.count_nonzero(near) > N_LEGS:  # more than the diagonal
        close = np.argwhere(np.triu(near, 1))
        i, j = (int(k) for k in close[0])  # the first pair in (i, j) order
        raise DesignError(f"{name}: joints of legs {i + 1} and {j + 1} coincide")


@dataclass(frozen=True, eq=False)
class Design:
    """A hexapod geometry, validated on construction (arrays are read-only copies).

    Attributes:
        base_joints: (6, 3) U-joint centres b_i in the base frame [m].
        platform_joints: (6, 3) S-joint centres a_i in the platform frame [m].
        leg_offsets: (6,) leg length L0_i at zero drive displacement [m], > 0.
        stroke: (q_min, q_max) drive displacement limits [m], or None when unlimited.
        leg_scales: (6,) leg scales s_i [-] in L_i = L0_i + s_i q_i (default all 1).
    """

    base_joints: Array
    platform_joints: Array
    leg_offsets: Array
    stroke: tuple[float, float] | None = field(default=None)
    leg_scales: Array = field(default_factory=lambda: np.ones(N_LEGS))

    def __post_init__(self) -> None:
        b = _vectors("base_joints", self.base_joints, (N_LEGS, 3))
        a = _vectors("platform_joints", self.platform_joints, (N_LEGS, 3))
        L0 = _vectors("leg_offsets", self.leg_offsets, (N_LEGS,))
        _check_distinct("base_joints", b)
        _check_distinct("platform_joints", a)
        if not (L0 > 0).all():
            i = int(np.argmin(L0 > 0))
            raise DesignError(
                f"leg_offsets: leg {i + 1} has non-positive offset {float(L0[i])!r} m"
            )
        scales = checked_scales("leg_scales", self.leg_scales)
        stroke = self.stroke
        if stroke is not None:
            s = _vectors("stroke", stroke, (2,))
            if not s[0] < s[1]:
                raise DesignError(
                    f"stroke: q_min {float(s[0])!r} must be below q_max {float(s[1])!r}"
                )
            if not s[0] + L0.min() > 0:
                raise DesignError("stroke: q_min would make a leg length zero or negative")
            stroke = (float(s[0]), float(s[1]))
        object.__setattr__(self, "base_joints", b)
        object.__setattr__(self, "platform_joints", a)
        object.__setattr__(self, "leg_offsets", L0)
        object.__setattr__(self, "stroke", stroke)
        object.__setattr__(self, "leg_scales", scales)

    def to_theta(self, model: Model = 36) -> Array:
        """Parameter vector (36,), (42,) or (48,) in the paper's order."""
        check_model(model)
        parts = [np.concatenate([self.platform_joints, self.base_joints], axis=1).reshape(-1)]
        if model >= 42:
            parts.append(self.leg_offsets)
        if model == 48:
            parts.append(self.leg_scales)
        return np.concatenate(parts)

    def with_theta(self, theta: ArrayLike) -> Design:
        """A copy whose joints (offsets for (42,), offsets and scales for (48,)) are `theta`'s."""
        t = np.asarray(theta, dtype=float)
        if t.ndim != 1 or t.size not in MODELS:
            raise DesignError(f"theta: expected shape (36,), (42,) or (48,), got {t.shape}")
        chains = t[:36].reshape(N_LEGS, 6)
        offsets = t[36:42] if t.size >= 42 else self.leg_offsets
        scales = t[42:48] if t.size == 48 else self.leg_scales
        return Design(chains[:, 3:], chains[:, :3], offsets, self.stroke, scales)

    def with_stroke(self, stroke: tuple[float, float] | None) -> Design:
        """A copy with another stroke."""
        return Design(
            self.base_joints, self.platform_joints, self.leg_offsets, stroke, self.leg_scales
        )

    def allclose(self, other: Design, atol: float = 0.0) -> bool:
        """True when joints, offsets and scales agree to `atol` and the strokes are equal."""
        return bool(
            np.allclose(self.to_theta(48), other.to_theta(48), rtol=0.0, atol=atol)
            and self.stroke == other.stroke
        )


def as_model(value: int) -> Model:
    """`value` as the parameter-model type (36, 42 or 48), checked: no cast needed."""
    for model in get_args(Model):
        if value == model:
            return cast(Model, model)
    raise DesignError(f"model: expected 36, 42 or 48, got {value!r}")


def check_model(model: int) -> None:
    """Raise unless `model` is 36, 42 or 48 (as_model's check, the value not needed)."""
    as_model(model)


def chain_size(model: Model) -> int:
    """Parameters per chain: 6 (a_i, b_i), 7 (and L0_i) or 8 (and s_i)."""
    check_model(model)
    return CHAIN_SIZE[model]


def parameter_names(model: Model = 36) -> tuple[str, ...]:
    """Names of the entries of theta, e.g. 'a1x', 'b3z', 'L0_6', 's_2'."""
    check_model(model)
    names = [f"{j}{i}{c}" for i in range(1, N_LEGS + 1) for j in "ab" for c in "xyz"]
    if model >= 42:
        names += [f"L0_{i}" for i in range(1, N_LEGS + 1)]
    if model == 48:
        names += [f"s_{i}" for i in range(1, N_LEGS + 1)]
    return tuple(names)


def chain_indices(leg: int, model: Model = 36) -> NDArray[np.intp]:
    """Indices into theta of leg `leg`'s parameters (0-based leg): a (3), b (3)[, L0[, s]]."""
    idx = list(range(6 * leg, 6 * leg + 6))
    if model >= 42:
        idx.append(36 + leg)
    if model == 48:
        idx.append(42 + leg)
    return np.array(idx, dtype=np.intp)


def _paired_circle(radius: float, centres_deg: Array, half_gap_deg: float) -> Array:
    angles = np.deg2rad(np.repeat(centres_deg, 2) + np.tile([-half_gap_deg, half_gap_deg], 3))
    return np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(6)], axis=1)


def hexapod_design(
    base_radius: float = 0.5,
    platform_radius: float = 0.3,
    base_pair_angle: float = 20.0,
    platform_pair_angle: float = 20.0,
    home_height: float = 0.6,
    stroke_length: float = 0.2,
) -> Design:
    """A symmetric hexapod with paired joints, from a few named dimensions.

    Base joints sit in three pairs on a circle of `base_radius` [m], `base_pair_angle`
    [deg] apart within a pair; platform joints likewise, the platform pairs turned by
    60 deg so each leg crosses from one base pair to the neighbouring platform pair.
    Joints lie in the z = 0 plane of their frame. The leg offsets put home (platform
    origin `home_height` [m] above the base origin, no rotation) at mid-stroke of a
    `stroke_length` [m] stroke starting at q = 0.
    """
    for name, value in (
        ("base_radius", base_radius),
        ("platform_radius", platform_radius),
        ("home_height", home_height),
        ("stroke_length", stroke_length),
    ):
        if not (math.isfinite(value) and value > 0):
            raise DesignError(f"{name}: must be a positive number of metres, got {value!r}")
    b = _paired_circle(base_radius, np.array([0.0, 120.0, 240.0]), base_pair_angle / 2)
    # Base pair k (legs 2k, 2k+1) reaches the platform pairs centred at 120k -/+ 60 deg.
    a_pairs = _paired_circle(
        platform_radius, np.array([60.0, 180.0, 300.0]), platform_pair_angle / 2
    )
    a = np.roll(a_pairs, 1, axis=0)
    home_lengths = np.linalg.norm(np.array([0.0, 0.0, home_height]) + a - b, axis=1)
    offsets = home_lengths - stroke_length / 2
    return Design(b, a, offsets, (0.0, stroke_length))


def default_design() -> Design:
    """The project's reference machine: base radius 0.5 m, platform radius 0.3 m, home 0.6 m."""
    return hexapod_design()
