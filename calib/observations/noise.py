"""The measurement noise model: tracker pose noise and encoder noise.

The tracker reports the platform pose with noise: position `p_meas = p + dp`,
`dp ~ N(0, sigma_position^2 I3)` [m], orientation `R_meas = exp(dphi) R` with the small
rotation `dphi ~ N(0, sigma_rotation^2 I3)` [rad] in base axes. Encoders read each drive
displacement with independent noise `N(0, sigma_encoder^2)` [m].

Metadata (a measurement file's sidecar JSON) carries it under the key `"noise"`:

    {"noise": {"sigma_position": 1e-6, "sigma_rotation": 5e-6, "sigma_encoder": 1e-7}}

That key is the only one read: whoever writes the file (the bench included) states the
noise in this vocabulary; other keys (a simulator's sensor settings) are provenance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, InputError
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.poses import Measurements

# Where the noise a result or campaign is weighed by came from (the JSON's "noise_origin";
# calib.estimation.noise_source chooses it).
ORIGIN_KEY = "noise_origin"
KINDS: tuple[str, ...] = ("given", "sidecar", "assumed", "estimated")

Array = NDArray[np.float64]
METADATA_KEY = "noise"
# The command-line options of the three sigmas (calib identify, bench run and sweep).
OPTION_NAMES = {
    "sigma_position": "--noise-pos",
    "sigma_rotation": "--noise-rot",
    "sigma_encoder": "--noise-enc",
}
FIELDS: tuple[str, ...] = ("sigma_position", "sigma_rotation", "sigma_encoder")


def sigma_value(what: str, value: object) -> float:
    """`value` as a standard deviation (a finite number >= 0), else InputError naming `what`."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"{what}: expected a number, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise InputError(f"{what}: must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class PoseNoise:
    """Standard deviations of the measurement noise.

    Attributes:
        sigma_position: tracker position noise per axis [m].
        sigma_rotation: tracker orientation noise per base axis (small rotation) [rad].
        sigma_encoder: encoder noise per leg [m].
    """

    sigma_position: float
    sigma_rotation: float
    sigma_encoder: float = 0.0

    def __post_init__(self) -> None:
        for name in FIELDS:
            object.__setattr__(self, name, sigma_value(f"noise {name}", getattr(self, name)))

    @property
    def can_weight(self) -> bool:
        """True when the residual covariance is positive definite at non-singular poses.

        It is, when the encoders are noisy or when both pose parts are: J_x is invertible
        away from singularities, so J_x Sigma J_x^T is definite iff Sigma is.
        """
        return self.sigma_encoder > 0 or (self.sigma_position > 0 and self.sigma_rotation > 0)

    def require_weighting(self) -> None:
        """Raise CalibError unless `can_weight`: a singular covariance cannot whiten residuals."""
        if not self.can_weight:
            raise CalibError(
                f"noise: cannot weight residuals with {self.describe()}; give a positive "
                "encoder sigma, or positive position and orientation sigmas"
            )

    def pose_covariance(self) -> Array:
        """(6, 6) covariance of the pose error (dp [m], dphi [rad])."""
        return np.diag([self.sigma_position**2] * 3 + [self.sigma_rotation**2] * 3)

    def scaled(self, factor: float) -> PoseNoise:
        """All three sigmas times `factor` (>= 0)."""
        return PoseNoise(
            self.sigma_position * factor, self.sigma_rotation * factor, self.sigma_encoder * factor
        )

    def to_metadata(self) -> dict[str, Any]:
        """`{"noise": {...}}`, to merge into a measurement file's metadata."""
        return {METADATA_KEY: {name: getattr(self, name) for name in FIELDS}}

    def describe(self, encoder_unit: str = "um") -> str:
        """A one-line description in report units (um, urad; the encoder's in
        `encoder_unit`, "urad" for a rotary actuator read in rad)."""
        return (
            f"tracker position sigma {self.sigma_position * 1e6:.4g} um, "
            f"orientation sigma {self.sigma_rotation * 1e6:.4g} urad, "
            f"encoder sigma {self.sigma_encoder * 1e6:.4g} {encoder_unit}"
        )


def estimated_noise(sigma: NDArray[np.float64]) -> PoseNoise:
    """The pose noise of REML component sigmas (position, rotation, encoder) (3,);
    CalibError when it cannot weight (noise-free data)."""
    noise = PoseNoise(float(sigma[0]), float(sigma[1]), float(sigma[2]))
    if not noise.can_weight:
        raise CalibError(
            f"--noise estimate: the residuals leave {noise.describe()}, which cannot "
            "weight them (noise-free data? then any weighting solves them exactly)"
        )
    return noise


def noise_from_metadata(metadata: Mapping[str, Any], source: str = "metadata") -> PoseNoise | None:
    """The noise recorded in metadata under `"noise"`, or None when absent.

    Raises InputError (naming `source` and the field) when the entry is present but malformed.
    """
    entry = metadata.get(METADATA_KEY)
    if entry is None:
        return None
    if not isinstance(entry, Mapping):
        raise InputError(f"{source}: '{METADATA_KEY}' must be an object with {', '.join(FIELDS)}")
    unknown = sorted(set(entry) - set(FIELDS))
    if unknown:
        raise InputError(f"{source}: '{METADATA_KEY}' has unknown field(s) {', '.join(unknown)}")
    missing = [f for f in FIELDS[:2] if f not in entry]
    if missing:
        raise InputError(f"{source}: '{METADATA_KEY}' lacks field(s) {', '.join(missing)}")
    try:
        return PoseNoise(**{k: entry[k] for k in FIELDS if k in entry})
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def check_plausible(
    noise: PoseNoise, positions: Array, encoders: Array, names: Mapping[str, str]
) -> None:
    """Refuse a sigma ten times larger than the motion it measures: the tracker position
    sigma against the spread (std) of the measured positions (n, 3) [m], the orientation
    sigma against 0.5 rad, the encoder sigma against the spread of the readings (n, 6) [m].
    Such a figure is a unit mistake (mm given as m: a factor 1000), and the fit would blame
    the poses instead; the margin of ten lets a repeatability campaign (poses that hardly
    move, sigma near the spread) through. `names` says where each sigma came from (an
    option or a file's field), for the message.
    """
    if len(positions) > 1 and not (
        np.ptp(positions, axis=0).any() or np.ptp(encoders, axis=0).any()
    ):
        # One pose repeated: no motion to judge a sigma by (every sigma would be "too
        # large"); the callers' checks of distinct poses name the repetition instead.
        return
    spread_p = float(np.sqrt(np.mean(np.var(positions, axis=0) * 3)))
    spread_q = float(np.sqrt(np.mean(np.var(encoders, axis=0))))
    limits = {
        "sigma_position": (
            10 * spread_p,
            f"ten times the spread of the positions ({spread_p:.3g} m)",
        ),
        "sigma_rotation": (0.5, "0.5 rad"),
        "sigma_encoder": (
            10 * spread_q,
            f"ten times the spread of the readings ({spread_q:.3g} m)",
        ),
    }
    for field_name, (limit, what) in limits.items():
        value = float(getattr(noise, field_name))
        if limit > 0 and value > limit:
            raise InputError(
                f"{names.get(field_name, field_name)}: {value:.3g} is more than {what}; units? "
                "(SI: m and rad)"
            )


def sample_measurements(
    positions: Array,
    rotations: Array,
    encoders: Array,
    noise: PoseNoise,
    rng: np.random.Generator,
    metadata: Mapping[str, Any] | None = None,
) -> Measurements:
    """Noisy measurements of true poses (n, 3) [m], (n, 3, 3) and encoder readings (n, 6) [m].

    Draws, in this order, position (n, 3), rotation (n, 3) and encoder (n, 6) noise from
    `rng`, so a seed fixes the draw. The noise is recorded in the metadata.
    """
    n = positions.shape[0]
    dp = rng.normal(0.0, noise.sigma_position, (n, 3))
    dphi = rng.normal(0.0, noise.sigma_rotation, (n, 3))
    dq = rng.normal(0.0, noise.sigma_encoder, (n, 6))
    R_meas = rotvec_to_matrix(dphi) @ rotations
    meta = {**(metadata or {}), **noise.to_metadata()}
    return Measurements(positions + dp, matrix_to_quat(R_meas), encoders + dq, meta)
