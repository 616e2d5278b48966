"""How a pose is approached, when it counts as settled, and what a settle produces.

bench.sim.session runs the simulation; this module holds its plain types and array helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bench.sim.sensors import EncoderModel, TrackerModel, pose_noise
from calib.errors import InputError, WorkspaceError
from calib.files.fields import require_positive, require_positive_int
from calib.mechanism.design import N_LEGS
from calib.observations.poses import Measurements
from mjcf.builder import (
    ENCODER_SLICE,
    GAP_SLICE,
    PLATFORM_POS_SLICE,
    PLATFORM_QUAT_SLICE,
    TRACKER_POS_SLICE,
    TRACKER_QUAT_SLICE,
    points_slice,
)

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
# Largest workspace move [m] and per-step contraction of the slowest mode (mjcf.options):
# a move settles to tol in about log(tol / move) / log(rate) steps.
_MOVE = 0.1
_RATE = 0.5
# Steps beyond that estimate before the first check: the measured spread (max - mean) of
# the settle step count over 300 workspace poses is 1-2 steps.
_SPREAD = 4
# Largest change of a leg's command per step [m] (10 m/s at the 1 ms step). The servos
# close half their error per step (mjcf.options), so a command given as a step moves the
# slides half the way in the first millisecond: at workspace moves (5-10 cm) the platform
# turns 0.3 rad per step (median), the loop closures fall 12 cm behind (median; metres at
# worst), and about 1 pose in 1000 blows up (MuJoCo resets it) or comes to rest in another
# assembly mode. Ramped at 1 cm per step, the platform turns at most 0.09 rad per step and
# the loops stay within 2 cm while it moves (no failure in 1e5 poses; the failures start
# at single steps of 8 cm); the settled state is the same equilibrium, 5 steps later.
COMMAND_STEP = 0.01


def ramp_steps(start: Array, target: Array, command_step: float) -> IntArray:
    """Steps (m,) over which commands (m, 6) go from `start` to `target` [m] (>= 1)."""
    move = np.max(np.abs(target - start), axis=1)
    out: IntArray = np.maximum(1, np.ceil(move / command_step)).astype(np.int64)
    return out


def ramp_controls(start: Array, target: Array, ramp: IntArray, done: IntArray, nstep: int) -> Array:
    """Controls (m, nstep, 6) for steps done + 1 .. done + nstep of m ramps.

    Each leg moves from `start` to `target` (m, 6) in equal increments over `ramp` (m,)
    steps, then holds the target itself (not an interpolation of it). A control depends
    only on its pose's own step number, never on the batch or the chunk it is simulated in.
    """
    t = done[:, None] + np.arange(1, nstep + 1)[None, :]
    fraction = np.minimum(1.0, t / ramp[:, None])[..., None]
    moving = start[:, None, :] + fraction * (target - start)[:, None, :]
    out: Array = np.where((t >= ramp[:, None])[..., None], target[:, None, :], moving)
    return out


def expected_settle_steps(position_tol: float) -> int:
    """Steps before the first check of a settle to position_tol [m] (first-chunk length).

    A workspace move settles to tol in about log(tol / move) / log(rate) steps after its
    ramp has ended; a ramp takes up to 10 steps, and the ramp's last increments leave less
    to settle, so by then the quickest third of workspace poses has settled (1e-13 m:
    measured 40-51 steps, mean 47.5) and the rest continue in short rounds.
    """
    return math.ceil(math.log(position_tol / _MOVE) / math.log(_RATE)) + _SPREAD


@dataclass(frozen=True)
class SettleCriterion:
    """How a pose is approached and when it counts as settled, checked at every step.

    Each leg's command is ramped from where the machine stands to its target, by at most
    command_step per step (COMMAND_STEP says why), as a real controller interpolates. A
    pose is settled once its ramp has ended and every joint speed is below velocity_tol
    and, with gravity off, every loop gap and every leg's tracking error |q - command|
    (encoder read against command, both drive displacements, not slide travel) is below
    position_tol (with gravity on both carry a static load sag, so only the speeds are
    checked). The modes contract by ~0.5 per step, so the distance still to travel is
    about one step of motion: velocity_tol defaults to position_tol / timestep. The
    chunking only sets how much is simulated between checks; the state recorded is the
    first settled step.

    Attributes:
        position_tol: [m]. velocity_tol: [m/s, rad/s] or None for position_tol / timestep.
        first_chunk: steps simulated before the first check (expected_settle_steps).
        chunk: steps added per round for the poses not yet settled.
        max_steps: beyond this the pose raises ConvergenceError.
        command_step: largest change of a leg's command per step [m].
    """

    position_tol: float = 1e-13
    velocity_tol: float | None = None
    first_chunk: int = expected_settle_steps(1e-13)
    chunk: int = 4
    max_steps: int = 4000
    command_step: float = COMMAND_STEP

    def __post_init__(self) -> None:
        require_positive("SettleCriterion", "position_tol", self.position_tol)
        if self.velocity_tol is not None:
            require_positive("SettleCriterion", "velocity_tol", self.velocity_tol)
        for name in ("first_chunk", "chunk", "max_steps"):
            require_positive_int("SettleCriterion", name, getattr(self, name))
        require_positive("SettleCriterion", "command_step", self.command_step)

    @classmethod
    def for_noise(
        cls, tracker: TrackerModel, encoder: EncoderModel, fraction: float = 1e-3
    ) -> SettleCriterion:
        """Settled to `fraction` of the smallest non-zero noise (1e-13 m if all ideal).

        With every sensor ideal this is the default criterion, so the noise-free fidelity
        bar is untouched; with noise the first check comes earlier (fewer steps per pose).
        """
        sigmas = [
            s for s in (tracker.position_sigma, encoder.noise_sigma, encoder.resolution) if s > 0
        ]
        tol = max(1e-13, fraction * min(sigmas)) if sigmas else 1e-13
        return cls(position_tol=tol, first_chunk=expected_settle_steps(tol))


@dataclass(frozen=True, eq=False)
class Settled:
    """The noise-free settled state of n commanded poses.

    Attributes:
        positions: (n, 3) true platform origin [m]. quaternions: (n, 4) true wxyz; both
            in the base frame.
        measured_positions: (n, 3) [m], measured_quaternions: (n, 4) wxyz: what a
            noise-free tracker reads (the target in the tracker frame; the platform pose
            above when the platform has no measuring frames).
        measured_points: (n, m, 3) what a noise-free point tracker reads [m]: its m
            reflectors in the tracker frame (the base frame without measuring frames);
            m = 0 on a platform without reflectors.
        encoders: (n, 6) true drive displacements q_i [m] (the slides stand at s_i q_i).
        commands: (n, 6) [m].
        steps: (n,) steps to settle. sim_time: (n,) simulated time at settling [s] (from
            home: the time this pose took; sequential: since the start of the path).
        loop_gap: (n,) largest loop-closure gap [m].
        states: (n, nstate) MuJoCo full-physics states (mjSTATE_FULLPHYSICS); (n, 0) when
            the settle was asked not to keep them (they are 60 % of the memory and only
            re-simulating a pose needs them).
    """

    positions: Array
    quaternions: Array
    measured_positions: Array
    measured_quaternions: Array
    measured_points: Array
    encoders: Array
    commands: Array
    steps: IntArray
    sim_time: Array
    loop_gap: Array
    states: Array = field(repr=False)


SETTLED_FIELDS: tuple[str, ...] = (
    "positions", "quaternions", "measured_positions", "measured_quaternions", "measured_points",
    "encoders", "commands", "steps", "sim_time", "loop_gap", "states",
)  # fmt: skip


def concatenate_settled(parts: list[Settled]) -> Settled:
    """The poses of several Settled in order, as one."""
    return Settled(*(np.concatenate([getattr(p, f) for p in parts]) for f in SETTLED_FIELDS))


def allocate_settled(commands: Array, n_targets: int, nstate: int) -> Settled:
    """A Settled for `commands` (n, 6) whose other arrays are filled by fill_settled."""
    n = commands.shape[0]
    return Settled(
        positions=np.empty((n, 3)),
        quaternions=np.empty((n, 4)),
        measured_positions=np.empty((n, 3)),
        measured_quaternions=np.empty((n, 4)),
        measured_points=np.empty((n, n_targets, 3)),
        encoders=np.empty((n, N_LEGS)),
        commands=commands,
        steps=np.zeros(n, dtype=np.int64),
        sim_time=np.empty(n),
        loop_gap=np.empty(n),
        states=np.empty((n, nstate)),
    )


def fill_settled(
    out: Settled, rows: slice, sensors: Array, steps: IntArray, states: Array, keep: bool
) -> None:
    """Write the settled sensor readings (m, nsensordata), step counts (m,) and full states
    (m, nstate) of poses `rows` into `out` (allocate_settled; kept states if `keep`)."""
    m = sensors.shape[0]
    out.positions[rows] = sensors[:, PLATFORM_POS_SLICE]
    out.quaternions[rows] = sensors[:, PLATFORM_QUAT_SLICE]
    out.measured_positions[rows] = sensors[:, TRACKER_POS_SLICE]
    out.measured_quaternions[rows] = sensors[:, TRACKER_QUAT_SLICE]
    n_targets = out.measured_points.shape[1]
    out.measured_points[rows] = sensors[:, points_slice(n_targets)].reshape(m, n_targets, 3)
    out.encoders[rows] = sensors[:, ENCODER_SLICE]
    out.steps[rows] = steps
    out.sim_time[rows] = states[:, 0]
    out.loop_gap[rows] = np.max(np.abs(sensors[:, GAP_SLICE]), axis=1)
    if keep:
        out.states[rows] = states


def check_commands(commands: ArrayLike, stroke: tuple[float, float] | None, first: int) -> Array:
    """Commands as (n, 6) [m]; WorkspaceError naming pose (from `first`), leg and limit if
    outside the stroke (q_min, q_max) [m]."""
    c = np.atleast_2d(np.asarray(commands, dtype=float))
    if c.ndim != 2 or c.shape[1] != N_LEGS:
        raise InputError(f"commands: expected shape (n, 6), got {c.shape}")
    bad = np.argwhere(~np.isfinite(c))
    if bad.size:
        raise InputError(f"pose {first + bad[0][0]}, leg {bad[0][1] + 1}: non-finite command")
    if stroke is not None:
        lo, hi = stroke
        for j, i in np.argwhere((c < lo) | (c > hi)):
            v = c[j, i]
            where = f"above stroke max {hi:g} m" if v > hi else f"below stroke min {lo:g} m"
            raise WorkspaceError(f"pose {first + j}, leg {i + 1}: command {v:.6g} m {where}")
    return c


def measure_settled(
    settled: Settled,
    tracker: TrackerModel,
    encoder: EncoderModel,
    seed: int,
    metadata: dict[str, Any],
) -> Measurements:
    """Draw sensor noise on a settled state (rng from `seed`: tracker then encoders); the
    measurements carry `metadata` (the session's) and the sensors' own.

    The tracker noise is drawn in the frame it measures in (its own, or the base).
    """
    rng = np.random.default_rng(seed)
    p, q = tracker.sample(settled.measured_positions, settled.measured_quaternions, rng)
    e = encoder.read(settled.encoders, rng)
    # The sensors for the record, their noise in calib's vocabulary for the weighting.
    noise = pose_noise(tracker, encoder)
    meta = {
        **metadata,
        "noise_seed": seed,
        "tracker": tracker.metadata(),
        "encoder": encoder.metadata(),
        "settle_steps_max": int(settled.steps.max()),
        **({} if noise is None else noise.to_metadata()),
    }
    return Measurements(p, q, e, meta)
