"""Rigid transforms and the two measuring frames of a tracker (DESIGN.md "Measuring frames").

A transform `T_ab` (position p_ab (3,) [m], rotation R_ab (3, 3)) maps frame-b coordinates
into frame a: `x_a = R_ab x_b + p_ab`. The tracker measures in its own frame t and sees a
target frame m fixed to the platform p:

    T_tm = T_tb T_bp(q; theta) T_pm

with `base_in_tracker = T_tb` and `marker_in_platform = T_pm`. In the JSON files each is
`{"position": [x, y, z], "quaternion": [qw, qx, qy, qz]}`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix

Array = NDArray[np.float64]
FRAME_KINDS: tuple[str, ...] = ("base", "tracker")
# A rotation matrix is orthonormal to round-off; beyond this it is not a rotation.
_ORTHONORMAL_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class Transform:
    """A rigid transform T_ab: x_a = rotation @ x_b + position.

    Attributes:
        position: (3,) origin of frame b in frame a [m].
        rotation: (3, 3) axes of frame b in frame a (proper rotation).
    """

    position: Array
    rotation: Array

    def __post_init__(self) -> None:
        p = np.array(self.position, dtype=float)
        R = np.array(self.rotation, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"transform position: expected 3 finite numbers, got {p.tolist()}")
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise InputError("transform rotation: expected a finite (3, 3) matrix")
        if np.max(np.abs(R @ R.T - np.eye(3))) > _ORTHONORMAL_TOLERANCE or np.linalg.det(R) <= 0:
            raise InputError("transform rotation: not a proper rotation matrix")
        p.setflags(write=False)
        R.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def identity(cls) -> Transform:
        return cls(np.zeros(3), np.eye(3))

    @classmethod
    def from_quaternion(cls, position: ArrayLike, quaternion: ArrayLike) -> Transform:
        """From a position (3,) [m] and a wxyz quaternion (4,) (normalised here)."""
        return cls(np.asarray(position, dtype=float), quat_to_matrix(np.asarray(quaternion)))

    @property
    def quaternion(self) -> Array:
        """(4,) wxyz, qw >= 0."""
        q = matrix_to_quat(self.rotation[None])[0]
        out: Array = q if q[0] >= 0 else -q
        return out

    def inverse(self) -> Transform:
        """T_ba."""
        return Transform(-self.rotation.T @ self.position, self.rotation.T)

    def compose(self, other: Transform) -> Transform:
        """self @ other: T_ab T_bc = T_ac."""
        return Transform(
            self.rotation @ other.position + self.position, self.rotation @ other.rotation
        )

    def apply(self, points: ArrayLike) -> Array:
        """Points (..., 3) of frame b in frame a."""
        x = np.asarray(points, dtype=float)
        out: Array = x @ self.rotation.T + self.position
        return out

    def to_dict(self) -> dict[str, Any]:
        """`{"position": [...], "quaternion": [qw, qx, qy, qz]}`."""
        return {"position": self.position.tolist(), "quaternion": self.quaternion.tolist()}


def transform_from_dict(data: Any, source: str, field: str) -> Transform:
    """Validate a `{"position", "quaternion"}` object; errors name `source` and `field`."""
    if not isinstance(data, dict) or set(data) != {"position", "quaternion"}:
        raise InputError(
            f"{source}: field {field}: expected an object with exactly 'position' and 'quaternion'"
        )
    values: dict[str, list[float]] = {}
    for key, size in (("position", 3), ("quaternion", 4)):
        v = data[key]
        if (
            not isinstance(v, list)
            or len(v) != size
            or not all(
                isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
                for c in v
            )
        ):
            raise InputError(f"{source}: field {field}.{key}: expected {size} finite numbers")
        values[key] = [float(c) for c in v]
    norm = math.sqrt(sum(c * c for c in values["quaternion"]))
    if abs(norm - 1.0) > 1e-3:
        raise InputError(f"{source}: field {field}.quaternion: norm {norm:.6g} is not 1")
    return Transform.from_quaternion(values["position"], values["quaternion"])


@dataclass(frozen=True, eq=False)
class Frames:
    """The measuring frames of a tracker campaign.

    Attributes:
        base_in_tracker: T_tb, the base frame in the tracker frame.
        marker_in_platform: T_pm, the measured target frame in the platform frame (identity
            for point trackers, whose targets are points of the platform frame).
    """

    base_in_tracker: Transform
    marker_in_platform: Transform

    @classmethod
    def identity(cls) -> Frames:
        """The ideal instrument: it measures the platform frame in the base frame."""
        return cls(Transform.identity(), Transform.identity())

    def to_dict(self) -> dict[str, Any]:
        return {
            "base_in_tracker": self.base_in_tracker.to_dict(),
            "marker_in_platform": self.marker_in_platform.to_dict(),
        }


def check_frame(frame: str) -> None:
    """Raise unless `frame` is 'base' or 'tracker'."""
    if frame not in FRAME_KINDS:
        raise InputError(f"frame: expected 'base' or 'tracker', got {frame!r}")


def platform_in_tracker(frames: Frames, p_bp: Array, R_bp: Array) -> tuple[Array, Array]:
    """What a pose tracker measures, T_tm = T_tb T_bp T_pm, for poses (n, 3), (n, 3, 3)."""
    tb, pm = frames.base_in_tracker, frames.marker_in_platform
    R_tm = tb.rotation @ R_bp @ pm.rotation
    p_tm = (R_bp @ pm.position + p_bp) @ tb.rotation.T + tb.position
    return p_tm, R_tm


def platform_in_base(frames: Frames, p_tm: Array, R_tm: Array) -> tuple[Array, Array]:
    """The platform poses T_bp = T_tb^-1 T_tm T_pm^-1 (n, 3), (n, 3, 3) of measured T_tm."""
    tb, pm = frames.base_in_tracker, frames.marker_in_platform
    R_tbT = tb.rotation.T
    R_bp = R_tbT @ R_tm @ pm.rotation.T
    p_bp = (p_tm - tb.position) @ R_tbT.T - R_bp @ pm.position
    return p_bp, R_bp
