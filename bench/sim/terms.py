"""Hidden non-geometric leg errors of the real machine: thermal growth and backlash.

Both act on the actuated slide: the encoder reads the drive's displacement q while the
leg is longer by `e_i = k_i (T - T_ref) + h_i d_i` (DESIGN.md, "Non-geometric terms").
The bench commands the slide to `q + e_i / s_i` (the slide stands at s_i q) and the
encoder reading is taken `e_i / s_i` short of the slide, so the MuJoCo platform settles
by physics where the longer legs put it and the readings are the drive's.

The campaign warms up by `temperature_drift` K (T = T_ref + drift (1 - exp(-3 j / (n-1)))
/ (1 - exp(-3)), pose j), read by one sensor with Gaussian noise `noise_temp` K; each leg's
approach direction is the sign of its move from home (the bench settles every pose from
home), written as dir1..dir6 (+1 outward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.mechanism.design import N_LEGS
from calib.mechanism.terms import DEFAULT_TEMPERATURE_REF, Covariates
from calib.observations.poses import Measurements

Array = NDArray[np.float64]


@dataclass(frozen=True)
class HiddenTerms:
    """Sizes of the hidden terms: per-leg thermal coefficients drawn uniformly in
    [0.25, 1] x `thermal` [m/K], lost motion in [0.25, 1] x `backlash` [m]; the warm-up
    `temperature_drift` [K] and the sensor noise `noise_temp` [K]."""

    thermal: float = 0.0
    backlash: float = 0.0
    temperature_drift: float = 0.0
    noise_temp: float = 0.0
    temperature_ref: float = DEFAULT_TEMPERATURE_REF

    def __post_init__(self) -> None:
        for name in ("thermal", "backlash", "temperature_drift", "noise_temp"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                option = "--" + name.replace("_", "-")
                raise InputError(f"{option}: must be a number >= 0, got {value!r}")

    @property
    def active(self) -> bool:
        """Any term hidden in the machine."""
        return self.thermal > 0 or self.backlash > 0

    def draw(self, rng: np.random.Generator) -> dict[str, Array]:
        """The hidden per-leg coefficients (6,) by term (only the terms present)."""
        out: dict[str, Array] = {}
        if self.thermal > 0:
            out["thermal"] = rng.uniform(0.25, 1.0, N_LEGS) * self.thermal
        if self.backlash > 0:
            out["backlash"] = rng.uniform(0.25, 1.0, N_LEGS) * self.backlash
        return out


def warm_up(n: int, drift: float, reference: float) -> Array:
    """(n,) true temperatures of a campaign warming up by `drift` K [deg C]."""
    if n < 2:
        return np.full(n, reference)
    out: Array = reference + drift * (1 - np.exp(-3.0 * np.arange(n) / (n - 1))) / (
        1 - np.exp(-3.0)
    )
    return out


def approach_directions(commands: Array, start: Array) -> Array:
    """(n, 6) +1 where leg i moved outward to reach its command from `start` (6,), else -1."""
    out: Array = np.where(commands >= start[None, :], 1.0, -1.0)
    return out


@dataclass(frozen=True, eq=False)
class TermCampaign:
    """The hidden terms of one campaign: coefficients, true and sensed temperatures (n,)
    [deg C], approach directions (n, 6), the true leg scales (6,) and the leg extension
    the terms make (n, 6) [m]; with a payload each pose's mass (n,) [kg] (compliance is
    realised by the springs of mjcf.compliance, not by the drive)."""

    hidden: HiddenTerms
    coefficients: dict[str, Array]
    temperature: Array
    sensed: Array
    directions: Array
    scales: Array
    mass: Array | None = None
    extension: Array = field(init=False)

    def __post_init__(self) -> None:
        e = np.zeros_like(self.directions)
        if "thermal" in self.coefficients:
            dT = self.temperature - self.hidden.temperature_ref
            e += self.coefficients["thermal"][None] * dT[:, None]
        if "backlash" in self.coefficients:
            e += self.coefficients["backlash"][None] * self.directions
        object.__setattr__(self, "extension", e)

    def drive(self, commands: Array) -> Array:
        """Slide commands (n, 6) that make the legs `extension` longer than `commands` do."""
        out: Array = commands + self.extension / self.scales[None]
        return out

    def measured(self, m: Measurements) -> Measurements:
        """`m` with the encoders read at the drive (the slide less the extension) and the
        campaign's covariates (the sensed temperature, the directions)."""
        n = len(m)
        T = np.repeat(self.sensed[:, None], N_LEGS, 1)
        covariates = Covariates(T, self.directions, self.mass)
        q = m.encoders - self.extension[:n] / self.scales[None]
        return Measurements(m.positions, m.quaternions, q, m.metadata, covariates)


def campaign_terms(
    hidden: HiddenTerms, commands: Array, home: Array, scales: Array, seeds: tuple[int, int]
) -> TermCampaign:
    """The terms of a campaign of `commands` (n, 6) settled from `home` (6,) on legs of
    true `scales` (6,): coefficients from seeds[0], the sensor's noise from seeds[1]."""
    coefficients = hidden.draw(np.random.default_rng(seeds[0]))
    n = commands.shape[0]
    T = warm_up(n, hidden.temperature_drift, hidden.temperature_ref)
    sensed = T + np.random.default_rng(seeds[1]).normal(0.0, hidden.noise_temp, n)
    d = approach_directions(commands, home)
    return TermCampaign(hidden, coefficients, T, sensed, d, scales)
