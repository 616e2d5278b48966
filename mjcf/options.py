"""Physical and numerical options of the MJCF hexapod model.

The defaults were tuned on the linearised step map (mujoco.mjd_transitionFD at home):
with them every mode of the closed-loop machine contracts by about 0.5 per step, so a
workspace move (<= 0.1 m) settles to 1e-13 m in ~42 steps whatever the timestep (all
rates are per step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from calib.errors import InputError
from calib.files.fields import require_nonnegative, require_positive, require_positive_int

STANDARD_GRAVITY = 9.81  # [m/s^2]
# Largest loop-closure gap [m] the design load may open: a tenth of the finest tracker
# noise the bench rehearses (1 um), so the loops stay rigid next to what a tracker sees.
LOOP_GAP_LIMIT = 1e-7
# The design load of the loops [m/s^2]: 2 g, the platform's weight (which the loops feel
# as ~1.1 g with the rods swinging on their U joints) and as much again for motion.
LOOP_LOAD = 2.0 * STANDARD_GRAVITY
# The smallest timestep [s]. The servos and loops are tuned per step, so accelerations grow
# as 1 / timestep^2: a 1 cm command step (the most the bench's ramp commands per step)
# peaks near 1.6e-3 / timestep^2 m/s^2 and MuJoCo declares divergence at 1e10 (mjMAXVAL),
# measured at 3 us; 10 us keeps a factor 6.
MIN_TIMESTEP = 1e-5


def max_timestep(
    timeconst: float = 2.0, dampratio: float = 0.5, impedance: float = 0.9999
) -> float:
    """The largest timestep [s] at which the loop closures stay stiff: 7.1 ms by default.

    The loops' solref time constant is `timeconst` steps, at least 2 (MuJoCo's refsafe
    clamps solref[0] >= 2 timestep), so their stiffness falls with the timestep: under an
    acceleration a a soft constraint settles at the gap (1 - d0) a (tau zeta)^2 (stiffness
    1 / (tau zeta)^2, the force scaled by the impedance d0; measured within 10 % on three
    sizes under gravity). The bound keeps that gap under LOOP_LOAD below LOOP_GAP_LIMIT.
    """
    per_load = (1.0 - impedance) * LOOP_LOAD * (timeconst * dampratio) ** 2
    return float((LOOP_GAP_LIMIT / per_load) ** 0.5)


def check_timestep(
    label: str,
    value: object,
    timeconst: float = 2.0,
    dampratio: float = 0.5,
    impedance: float = 0.9999,
) -> None:
    """Raise InputError (one line, naming `label`) unless `value` is a timestep from
    MIN_TIMESTEP up to the one that keeps the loops stiff (max_timestep)."""
    if not (isinstance(value, int | float) and not isinstance(value, bool) and value > 0):
        raise InputError(f"{label}: must be a positive finite number [s], got {value!r}")
    if value < MIN_TIMESTEP:
        raise InputError(
            f"{label}: {value:g} s is below {MIN_TIMESTEP:g} s, where the per-step tuned servos' "
            "accelerations near MuJoCo's divergence limit (a 1 cm command step diverges at 3 us)"
        )
    bound = max_timestep(timeconst, dampratio, impedance)
    if not value <= bound:
        raise InputError(
            f"{label}: {value:g} s is above {bound:.3g} s, where the loop closures turn soft "
            f"(their time constant is {timeconst:g} steps, refsafe's minimum being 2, so a 2 g "
            f"load would open them by more than {LOOP_GAP_LIMIT:g} m)"
        )


@dataclass(frozen=True)
class ModelOptions:
    """How a design is turned into a simulated machine.

    Attributes:
        gravity: gravity on (-z, 9.81 m/s^2) or off (pure geometry).
        timestep: integration step [s].
        platform_mass: moving platform mass [kg]; inertia of a disc of the joints' radius.
        link_mass: mass of each leg link (cylinder and rod) [kg].
        drive_armature: reflected drive inertia on each slide [kg]: rotor inertia times the
            squared screw ratio, J (2 pi / lead)^2. 30 kg is J = 1.9e-5 kg m^2 (rotor and
            coupling of a few-hundred-watt AC servo) through a 5 mm lead ball screw:
            1.9e-5 * (2 pi / 0.005)^2 = 30. Numerically it dominates the leg-space mass
            (platform 1 kg, links 0.1 kg), so the leg-space modes have nearly equal mass
            and one (kp, kv) pair damps them all; it has no weight, so gravity sag is set
            by the platform alone.
        servo_bandwidth: servo damping per step, d = kv dt / m [-] for the heaviest
            leg-space mode m; kp then follows for discrete critical damping (servo_gains),
            where both eigenvalues of the step map are 1 / sqrt(1 + d) (0.41 per step for d = 5).
            The lighter modes get a larger kp / m and overshoot as d grows; measured mean
            settle steps to 1e-13 m on 300 workspace poses: d = 3: 48.6, 4: 44.4, 5: 41.9,
            6: 39.9, 8: 43.7. 5 keeps a margin from where the lighter modes take over.
        solref_timeconst: loop-closure time constant in steps (>= 2: MuJoCo's refsafe).
        solref_dampratio: loop-closure damping ratio; 0.5 with a 2-step time constant
            makes the gap correction dead-beat (b dt = 1, k dt^2 = 1).
        impedance: loop-closure solimp d0 = dwidth, the stiff fraction of the constraint.
        tolerance: Newton solver tolerance [-].
        iterations: Newton iteration limit.
        leg_stiffness: per-leg spring stiffness (6,) [N/m] in series with each drive (a
            second slide in each leg, mjcf.compliance), or None (rigid legs).
        payload: mass of a body on the platform at payload_com [kg] (gravity then acts on
            it); payload_tuning: the heaviest payload the servos and springs are tuned
            for [kg] (>= payload; 0: payload), so every level of a campaign shares gains.
        payload_com: the payload's centre of mass in the platform frame (3,) [m].
    """

    gravity: bool = False
    timestep: float = 1e-3
    platform_mass: float = 1.0
    link_mass: float = 0.1
    drive_armature: float = 30.0
    servo_bandwidth: float = 5.0
    solref_timeconst: float = 2.0
    solref_dampratio: float = 0.5
    impedance: float = 0.9999
    tolerance: float = 1e-14
    iterations: int = 100
    leg_stiffness: tuple[float, ...] | None = None
    payload: float = 0.0
    payload_tuning: float = 0.0
    payload_com: tuple[float, float, float] = (0.0, 0.0, 0.0)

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
            require_positive("ModelOptions", name, getattr(self, name))
        require_nonnegative("ModelOptions", "drive_armature", self.drive_armature)
        require_positive_int("ModelOptions", "iterations", self.iterations)
        self._check_load()
        if not (isinstance(self.solref_timeconst, int | float) and self.solref_timeconst >= 2):
            raise InputError(
                f"ModelOptions.solref_timeconst: must be >= 2 steps, got {self.solref_timeconst!r}"
            )
        if not (isinstance(self.impedance, float) and 0 < self.impedance < 1):
            raise InputError(f"ModelOptions.impedance: must be in (0, 1), got {self.impedance!r}")
        check_timestep(
            "ModelOptions.timestep",
            self.timestep,
            self.solref_timeconst,
            self.solref_dampratio,
            self.impedance,
        )

    def _check_load(self) -> None:
        """The springs (6 positive finite stiffnesses) and the payload (mass, tuning, com)."""
        k = self.leg_stiffness
        if k is not None and not (
            isinstance(k, tuple)
            and len(k) == 6
            and all(isinstance(v, float) and math.isfinite(v) and v > 0 for v in k)
        ):
            raise InputError(f"ModelOptions.leg_stiffness: expected 6 numbers > 0 [N/m], got {k!r}")
        require_nonnegative("ModelOptions", "payload", self.payload)
        require_nonnegative("ModelOptions", "payload_tuning", self.payload_tuning)
        if self.payload_tuning and self.payload > self.payload_tuning:
            raise InputError(
                f"ModelOptions.payload: {self.payload:g} kg above payload_tuning "
                f"{self.payload_tuning:g} kg, the heaviest the servos are tuned for"
            )
        com = self.payload_com
        if not (len(com) == 3 and all(math.isfinite(float(c)) for c in com)):
            raise InputError(f"ModelOptions.payload_com: expected [x, y, z] [m], got {com!r}")

    @property
    def loaded(self) -> bool:
        """A payload body on the platform (and gravity on it)."""
        return self.payload > 0 or self.payload_tuning > 0

    @property
    def tuning_payload(self) -> float:
        """The payload the servo gains and the springs' damping are computed for [kg]."""
        return max(self.payload, self.payload_tuning)

    @property
    def gravity_vector(self) -> tuple[float, float, float]:
        """(3,) gravity [m/s^2]: on with `gravity` or a payload (which then weighs alone:
        mjcf.compliance compensates the other bodies' weight unless `gravity`)."""
        on = self.gravity or self.loaded
        return (0.0, 0.0, -STANDARD_GRAVITY if on else 0.0)
