"""Sensor models drawn on top of the noise-free settled state: tracker and encoders."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.files.fields import require_nonnegative
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix, rotvec_to_matrix
from calib.observations.noise import PoseNoise

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TrackerModel:
    """A pose tracker (laser tracker, photogrammetry) sensing the platform or a target on it.

    Noise is drawn in the frame the poses are given in: the base frame, or the tracker's
    own frame when it measures there. Position noise per axis sigma = position_sigma +
    distance_coefficient * distance to `location` [m]; orientation noise a small rotation
    in that frame's axes, R_meas = exp(dphi) R, each component with orientation_sigma
    [rad]. With probability outlier_rate a pose gets an extra position error of
    outlier_magnitude [m] per axis (normal).

    Attributes:
        position_sigma: [m]. orientation_sigma: [rad].
        distance_coefficient: [m per m of distance].
        location: tracker position (3,) [m] in the frame of the poses (the origin when
            the tracker measures in its own frame).
        outlier_rate: [-] in [0, 1]. outlier_magnitude: [m].
    """

    position_sigma: float = 10e-6
    orientation_sigma: float = 50e-6
    distance_coefficient: float = 0.0
    location: tuple[float, float, float] = (2.0, 0.0, 1.0)
    outlier_rate: float = 0.0
    outlier_magnitude: float = 1e-3

    def __post_init__(self) -> None:
        for name in (
            "position_sigma",
            "orientation_sigma",
            "distance_coefficient",
            "outlier_magnitude",
        ):
            require_nonnegative("TrackerModel", name, getattr(self, name))
        if not (isinstance(self.outlier_rate, int | float) and 0 <= self.outlier_rate <= 1):
            raise InputError(
                f"TrackerModel.outlier_rate: must be in [0, 1], got {self.outlier_rate!r}"
            )
        loc = np.asarray(self.location, dtype=float)
        if loc.shape != (3,) or not np.all(np.isfinite(loc)):
            raise InputError(
                f"TrackerModel.location: expected 3 finite numbers, got {self.location!r}"
            )
        object.__setattr__(self, "location", tuple(float(v) for v in loc))

    @classmethod
    def ideal(cls) -> TrackerModel:
        """A noise-free tracker."""
        return cls(position_sigma=0.0, orientation_sigma=0.0)

    @property
    def is_ideal(self) -> bool:
        return (
            self.position_sigma == 0
            and self.orientation_sigma == 0
            and self.distance_coefficient == 0
            and (self.outlier_rate == 0 or self.outlier_magnitude == 0)
        )

    def sample(
        self, positions: Array, quaternions: Array, rng: np.random.Generator
    ) -> tuple[Array, Array]:
        """Measured positions (n, 3) [m] and wxyz quaternions (n, 4) of true poses.

        Draw order (fixed, so a seed reproduces): position (n, 3), rotation (n, 3), outlier
        flags (n,), outlier errors (n, 3).
        """
        p = np.asarray(positions, dtype=float)
        q = np.asarray(quaternions, dtype=float)
        n = p.shape[0]
        distance = np.linalg.norm(p - np.asarray(self.location)[None], axis=1)
        sigma = self.position_sigma + self.distance_coefficient * distance
        p_meas = p + rng.normal(0.0, 1.0, (n, 3)) * sigma[:, None]
        dphi = rng.normal(0.0, self.orientation_sigma, (n, 3))
        outlier: NDArray[np.bool_] = np.asarray(rng.random(n) < self.outlier_rate)
        p_meas += outlier[:, None] * rng.normal(0.0, self.outlier_magnitude, (n, 3))
        if self.orientation_sigma == 0:
            return p_meas, q.copy()
        q_meas = matrix_to_quat(rotvec_to_matrix(dphi) @ quat_to_matrix(q))
        # Keep the hemisphere of the input so a noise-free component stays continuous.
        sign = np.where(np.sum(q_meas * q, axis=1) < 0, -1.0, 1.0)
        return p_meas, q_meas * sign[:, None]

    def metadata(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class EncoderModel:
    """Drive encoders: additive normal noise then quantisation (0 = ideal).

    Attributes:
        resolution: quantisation step [m]. noise_sigma: [m].
    """

    resolution: float = 0.0
    noise_sigma: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative("EncoderModel", "resolution", self.resolution)
        require_nonnegative("EncoderModel", "noise_sigma", self.noise_sigma)

    def read(self, q: Array, rng: np.random.Generator) -> Array:
        """Readings (n, 6) [m] of true displacements q (n, 6) [m]; draws (n, 6) normals."""
        out: Array = np.asarray(q, dtype=float) + rng.normal(0.0, self.noise_sigma, np.shape(q))
        if self.resolution > 0:
            out = np.round(out / self.resolution) * self.resolution
        return out

    def metadata(self) -> dict[str, object]:
        return asdict(self)


def pose_noise(tracker: TrackerModel, encoder: EncoderModel) -> PoseNoise | None:
    """The sensors' noise in calib's vocabulary (the sidecar's "noise", calib.observations.noise),
    or
    None when calib's model cannot express it (noise growing with distance, outliers).

    An encoder quantisation step s adds variance s^2 / 12 (uniform rounding error).
    """
    if tracker.distance_coefficient != 0 or tracker.outlier_rate != 0:
        return None
    sq = math.sqrt(encoder.noise_sigma**2 + encoder.resolution**2 / 12.0)
    return PoseNoise(tracker.position_sigma, tracker.orientation_sigma, sq)
