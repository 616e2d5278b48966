"""A loaded machine: a payload on the platform held by hidden springs in the legs.

The payload sits at PAYLOAD_COM on the platform; pose j of a campaign carries the
fraction `levels[j % k]` of it (the CSV's `mass` column), and the nominal's `"load"` says
where it sits. Each leg's compliance c_i = 1 / k_i is drawn in [0.25, 1] /
leg_stiffness; mjcf.compliance realises the springs and the payload in MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.terms import Load, TermSettings
from mjcf.compliance import loaded_armature
from mjcf.options import ModelOptions

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
# [m] platform frame: a payload sitting on the platform, its centre of mass 5 cm above.
PAYLOAD_COM = (0.0, 0.0, 0.05)
# [s] The loaded machine's timestep: the springs' armature is drawn from k dt^2
# (mjcf.compliance), so the payload's inertia slows the settle less the larger the step.
# Mean settle steps, 50 kg on 5e7 N/m and 200 kg on 1e7 N/m (levels 0, 0.5, 1; the rigid
# machine 47.6): 1 ms: 83, 313 (the springs' armature as before, at half the drives'),
# 87 and diverged (the per-leg armature); 3 ms: 54, 172; 5 ms: 51, 73 (mjcf.compliance).
# Below mjcf.options.max_timestep (7.1 ms); the loops' softness grows as the timestep
# squared and is made up for by mjcf.compliance.stiffen_loops (the bench's own
# deflection, bench.run.terms.unmodelled_deflection: 1.9e-12 m at 50 and 200 kg).
LOADED_TIMESTEP = 5e-3


@dataclass(frozen=True)
class Loading:
    """The payload [kg] (0: none), the legs' stiffness scale [N/m] and the levels
    (fractions of the payload, cycled along a campaign)."""

    payload: float = 0.0
    leg_stiffness: float = 0.0
    levels: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        for name in ("payload", "leg_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                option = "--" + name.replace("_", "-")
                raise InputError(f"{option}: must be a finite number >= 0, got {value!r}")
        if (self.payload > 0) != (self.leg_stiffness > 0):
            raise InputError(
                "--payload and --leg-stiffness: give both (a payload held by the legs' springs)"
            )
        levels = self.levels
        if not (
            isinstance(levels, tuple)
            and levels
            and all(isinstance(v, float) and 0 <= v <= 1 for v in levels)
        ):
            raise InputError(
                f"--payload-levels: expected fractions of the payload in [0, 1], got {levels!r}"
            )

    @property
    def active(self) -> bool:
        """A payload on springs."""
        return self.payload > 0

    def compliance(self, rng: np.random.Generator) -> Array:
        """The legs' hidden compliance (6,) [m/N]."""
        out: Array = rng.uniform(0.25, 1.0, N_LEGS) / self.leg_stiffness
        return out

    def options(self, design: Design, compliance: Array, gravity: bool = False) -> ModelOptions:
        """The simulated machine's options: springs 1 / compliance, the payload, the
        servos tuned for it (mjcf.compliance.loaded_armature), LOADED_TIMESTEP."""
        options = ModelOptions(
            gravity=gravity,
            timestep=LOADED_TIMESTEP,
            leg_stiffness=tuple(float(v) for v in 1.0 / compliance),
            payload=self.payload,
            payload_tuning=self.payload,
            payload_com=PAYLOAD_COM,
        )
        return dataclasses.replace(options, drive_armature=loaded_armature(design, options))

    @property
    def masses(self) -> tuple[float, ...]:
        """The payload masses [kg] of the levels (none without a payload)."""
        return tuple(self.payload * f for f in self.levels) if self.active else ()

    def pose_levels(self, n: int) -> IntArray | None:
        """(n,) each pose's level (cycled), None without a payload."""
        if not self.active:
            return None
        out: IntArray = np.arange(n, dtype=np.int64) % len(self.levels)
        return out

    def pose_mass(self, n: int) -> Array | None:
        """(n,) each pose's payload mass [kg] (the CSV's mass column), None without."""
        levels = self.pose_levels(n)
        if levels is None:
            return None
        out: Array = np.asarray(self.masses)[levels]
        return out

    @property
    def settings(self) -> TermSettings:
        """What a nominal says of the terms: T_ref and, with a payload, the load."""
        return TermSettings(load=Load(self.payload, PAYLOAD_COM)) if self.active else TermSettings()
