"""Physical and numerical options of the MJCF hexapod model.

The defaults were tuned on the linearised step map (mujoco.mjd_transitionFD at home):
with them every mode of the closed-loop machine contracts by about 0.55 per step, so a
0.1 m move settles to 1e-13 m in ~50 steps whatever the timestep (all rates are per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calib.errors import InputError

STANDARD_GRAVITY = 9.81  # [m/s^2]


def _positive(name: str, value: object) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise InputError(f"ModelOptions.{name}: must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class ModelOptions:
    """How a design is turned into a simulated machine.

    Attributes:
        gravity: gravity on (-z, 9.81 m/s^2) or off (pure geometry).
        timestep: integration step [s].
        platform_mass: moving platform mass [kg]; inertia of a disc of the joints' radius.
        link_mass: mass of each leg link (cylinder and rod) [kg].
        drive_armature: reflected drive inertia on each slide [kg] (rotor inertia times the
            squared screw ratio). It makes the slide heavy in its own direction without
            weight, which keeps the explicit servo spring stable against the light rod.
        servo_bandwidth: servo damping per step, kv dt / m [-] for the heaviest leg-space
            mode m; kp then follows for discrete critical damping (see servo_gains).
        solref_timeconst: loop-closure time constant in steps (>= 2: MuJoCo's refsafe).
        solref_dampratio: loop-closure damping ratio; 0.5 with a 2-step time constant
            makes the gap correction dead-beat (b dt = 1, k dt^2 = 1).
        impedance: loop-closure solimp d0 = dwidth, the stiff fraction of the constraint.
        tolerance: Newton solver tolerance [-].
        iterations: Newton iteration limit.
    """

    gravity: bool = False
    timestep: float = 1e-3
    platform_mass: float = 1.0
    link_mass: float = 0.1
    drive_armature: float = 30.0
    servo_bandwidth: float = 3.0
    solref_timeconst: float = 2.0
    solref_dampratio: float = 0.5
    impedance: float = 0.9999
    tolerance: float = 1e-14
    iterations: int = 100

    def __post_init__(self) -> None:
        if not isinstance(self.gravity, bool):
            raise InputError(f"ModelOptions.gravity: must be a bool, got {self.gravity!r}")
        for name in (
            "timestep",
            "platform_mass",
            "link_mass",
            "servo_bandwidth",
            "solref_dampratio",
            "tolerance",
        ):
            _positive(name, getattr(self, name))
        if not (isinstance(self.drive_armature, int | float) and self.drive_armature >= 0):
            raise InputError(
                f"ModelOptions.drive_armature: must be >= 0 kg, got {self.drive_armature!r}"
            )
        if not (isinstance(self.solref_timeconst, int | float) and self.solref_timeconst >= 2):
            raise InputError(
                f"ModelOptions.solref_timeconst: must be >= 2 steps, got {self.solref_timeconst!r}"
            )
        if not (isinstance(self.impedance, float) and 0 < self.impedance < 1):
            raise InputError(f"ModelOptions.impedance: must be in (0, 1), got {self.impedance!r}")
        if not (isinstance(self.iterations, int) and self.iterations > 0):
            raise InputError(
                f"ModelOptions.iterations: must be a positive integer, got {self.iterations!r}"
            )

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """(3,) gravity [m/s^2]."""
        return (0.0, 0.0, -STANDARD_GRAVITY if self.gravity else 0.0)
