"""The bench's point tracker: a laser tracker following reflectors on the platform.

MuJoCo's position sensors report the reflectors noise-free (bench.sim.session: the `targets`
sites of mjcf.builder, in the tracker frame or the base frame); `PointTrackerModel` draws
the tracker's noise on top and `measure_points` makes the point measurements a real
machine's file would hold (calib.observations.points), metadata included.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.sim.sensors import EncoderModel
from bench.sim.settled import Settled
from calib.files.fields import require_nonnegative
from calib.observations.points import PointMeasurements, PointNoise

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PointTrackerModel:
    """A laser tracker reading the position of each reflector, no orientation.

    Noise per coordinate of each point: normal, std sigma_point + distance_coefficient *
    range, the range being the point's distance from the origin of the frame the points
    are given in. In its own frame that is the tracker; in the base frame the ideal
    instrument stands at the base origin. Either way this is calib's point noise model
    (calib.estimation.point_problem), so the weights the identification uses are the true ones.

    Attributes:
        sigma_point: [m]. distance_coefficient: [m per m of range].
    """

    sigma_point: float = 10e-6
    distance_coefficient: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative("PointTrackerModel", "sigma_point", self.sigma_point)
        require_nonnegative("PointTrackerModel", "distance_coefficient", self.distance_coefficient)

    @property
    def is_ideal(self) -> bool:
        return self.sigma_point == 0 and self.distance_coefficient == 0

    def sample(self, points: Array, rng: np.random.Generator) -> Array:
        """Measured points (n, m, 3) [m] of true points (n, m, 3); draws (n, m, 3) normals."""
        y = np.asarray(points, dtype=float)
        sigma = self.sigma_point + self.distance_coefficient * np.linalg.norm(y, axis=-1)
        out: Array = y + rng.normal(0.0, 1.0, y.shape) * sigma[..., None]
        return out

    def noise(self, encoder: EncoderModel) -> PointNoise | None:
        """What calib weights by, None for an ideal tracker (PointNoise needs a point sigma).

        An encoder quantisation step s adds variance s^2 / 12, as for the pose tracker
        (calib.observations.noise reads the bench's pose sensors the same way).
        """
        if self.is_ideal:
            return None
        sq = math.sqrt(encoder.noise_sigma**2 + encoder.resolution**2 / 12.0)
        return PointNoise(self.sigma_point, self.distance_coefficient, sq)

    def metadata(self) -> dict[str, object]:
        return asdict(self)


def measure_points(
    settled: Settled,
    tracker: PointTrackerModel,
    encoder: EncoderModel,
    seed: int,
    session_metadata: dict[str, Any],
) -> PointMeasurements:
    """Draw point and encoder noise on a settled state (rng from `seed`: points, encoders).

    The metadata is the session's (frame, model options, settle criterion), the noise seed,
    the sensor configuration and, when the tracker is not ideal, `"point_noise"`
    (PointNoise.to_metadata()), which `calib identify` weights by. A noise-free file
    carries none, and calib then weights by an assumed tracker: on exact data any weighting
    gives the exact solution. Nothing of the hidden truth.
    """
    if settled.measured_points.shape[1] == 0:
        raise ValueError("measure_points: the platform carries no reflectors")
    rng = np.random.default_rng(seed)
    y = tracker.sample(settled.measured_points, rng)
    q = encoder.read(settled.encoders, rng)
    noise = tracker.noise(encoder)
    meta = {
        **session_metadata,
        "noise_seed": seed,
        "point_tracker": tracker.metadata(),
        "encoder": encoder.metadata(),
        "settle_steps_max": int(settled.steps.max()),
        **({} if noise is None else noise.to_metadata()),
    }
    return PointMeasurements(y, q, meta)
