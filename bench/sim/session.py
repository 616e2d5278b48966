"""A measurement session: command legs, settle the servo dynamics, read the sensors.

Every pose is reached by simulated dynamics (never by writing a state computed from the
hidden geometry), in one of two ways:

- from home (default): every pose starts from the home keyframe, so poses are independent
  and are settled in parallel with mujoco.rollout; each trajectory depends only on its
  own command, which makes the result bit-identical whatever the number of threads and
  however the poses are split into batches;
- sequential: each pose starts from the state in which the previous one settled, as a
  real machine moves along a path (serial by nature, one thread).

Without gravity the settled pose is the true FK of the command either way, so both modes
agree to the settle tolerance.

The controller ramps each command from where the machine stands to its target, at most
SettleCriterion.command_step per step (bench.sim.settled.COMMAND_STEP): a command given as
a step threw the platform through tenths of a radian per step with the loop closures
centimetres open, and about 1 pose in 1000 blew up or came to rest in another assembly
mode. Every settled pose is still checked against the forward kinematics of its command
(the truth's: a check, never a state written into the simulation); one that came to rest
elsewhere raises, naming it.

Poses are simulated `batch` at a time, so memory is bounded whatever their number: per
step only the batch is held, and per pose only what Settled keeps (the full states only
when asked). Messages number poses from `first`, the caller's numbering (the run's).

The tracker reads what MuJoCo's frame sensors report: the platform frame in the base
frame, or, on a platform with measuring frames, the target frame in the tracker frame;
a point tracker its reflectors' positions in the same frame (bench.sim.points draws its noise).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any, Literal

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import ArrayLike, NDArray

from bench.common.errors import SimulationError
from bench.sim.real import RealPlatform
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.settled import (
    COMMAND_STEP,
    SETTLED_FIELDS,
    SettleCriterion,
    Settled,
    allocate_settled,
    check_commands,
    concatenate_settled,
    expected_settle_steps,
    fill_settled,
    measure_settled,
    ramp_controls,
    ramp_steps,
)
from calib.errors import ConvergenceError, InputError, WorkspaceError
from calib.files.fields import require_positive_int
from calib.mechanism.fk import FKResult
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import Measurements
from mjcf.builder import (
    ENCODER_SLICE,
    GAP_SLICE,
    HOME_KEY,
    PLATFORM_POS_SLICE,
    PLATFORM_QUAT_SLICE,
    build_model,
)
from mjcf.options import ModelOptions
from mjcf.physical import true_displacements, true_poses

__all__ = [
    "COMMAND_STEP", "SETTLED_FIELDS", "Session", "SettleCriterion", "Settled", "Start",
    "concatenate_settled", "expected_settle_steps",
]  # fmt: skip

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]
Start = Literal["home", "sequential"]
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
# A settled pose further than this from the FK of its command [m, and rad] is in another
# assembly mode: those are centimetres away; the gravity-on sag is nanometres.
_BRANCH_TOL = 1e-4
# Poses per rollout: 256 poses of the first chunk's 54 steps hold about 10 MB of per-step
# states, sensors and controls, and keep both threads busy (rollout deals them out in
# chunks of a tenth per thread).
BATCH = 256


class Session:
    """Drives one real platform: commands in, settled noise-free state and measurements out.

    Args:
        platform: nominal (for the commands) and true (simulated) designs, and the true
            measuring frames if the tracker measures in its own frame, and the reflectors
            of a point tracker.
        options: model options (gravity, timestep, ...).
        criterion: approach and settle criterion.
        threads: MuJoCo threads for the rollouts (results do not depend on it).
        batch: poses per rollout (memory; results do not depend on it).
        payloads: payload masses [kg] a campaign cycles through (one model each, the
            options' payload replaced, mjcf.compliance); settle's `levels` index them.
    """

    def __init__(
        self,
        platform: RealPlatform,
        options: ModelOptions | None = None,
        criterion: SettleCriterion | None = None,
        threads: int = 2,
        batch: int = BATCH,
        payloads: tuple[float, ...] = (),
    ) -> None:
        require_positive_int("Session", "threads", threads)
        require_positive_int("Session", "batch", batch)
        self.platform = platform
        self.options = ModelOptions() if options is None else options
        self.criterion = SettleCriterion() if criterion is None else criterion
        self.batch = batch
        targets = None if platform.targets is None else platform.targets.true
        self.models = [
            build_model(platform.true, o, frames=platform.frames, targets=targets)
            for o in [replace(self.options, payload=m) for m in payloads] or [self.options]
        ]
        self._start(self.models[0], 0 if targets is None else targets.shape[0], threads)

    def _start(self, model: mujoco.MjModel, n_targets: int, threads: int) -> None:
        """Hold `model` (built at home, `n_targets` reflectors) with one MjData per thread."""
        self.model = model
        self.n_targets = n_targets
        self.datas = [mujoco.MjData(self.model) for _ in range(threads)]
        data = self.datas[0]
        mujoco.mj_resetDataKeyframe(self.model, data, self.model.key(HOME_KEY).id)
        mujoco.mj_forward(self.model, data)
        self._raise_on_warning("home")
        self.home_state = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, data, self.home_state, _STATE)
        self.home_ctrl = np.array(self.model.key(HOME_KEY).ctrl, dtype=float)
        self._qvel_at = mujoco.mj_stateSize(
            self.model, mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS
        )

    def nominal_commands(self, positions: ArrayLike, quaternions: ArrayLike) -> Array:
        """Leg commands (n, 6) [m]: the nominal inverse kinematics of target poses."""
        p = np.atleast_2d(np.asarray(positions, dtype=float))
        R = quat_to_matrix(np.atleast_2d(np.asarray(quaternions, dtype=float)))
        return inverse_kinematics(self.platform.nominal, p, R)

    def check_commands(self, commands: ArrayLike, first: int = 0) -> Array:
        """Commands as (n, 6) [m]; WorkspaceError naming pose, leg and limit if outside stroke.

        first: the number of pose 0 in the messages.
        """
        return check_commands(commands, self.platform.true.stroke, first)

    def _raise_on_warning(self, what: str) -> None:
        for data in self.datas:
            # The counters as one array (a view): per-warning access costs 50 us a call.
            counts = data.warning.number
            if counts.any():
                k = int(np.argmax(counts > 0))
                name = mujoco.mjtWarning(k).name
                raise SimulationError(
                    f"{what}: MuJoCo warning {name} ({counts[k]}x, last info"
                    f" {data.warning[k].lastinfo})"
                )

    def _clear_warnings(self) -> None:
        # rollout clears the counters of the data it uses, not of a thread's data that
        # got no pose this time: left over, a failed settle's warning would fail the next.
        for data in self.datas:
            data.warning.number[:] = 0

    def _settled_mask(
        self, states: Array, sensors: Array, commands: Array, ramped: NDArray[np.bool_]
    ) -> NDArray[np.bool_]:
        """(m, k) per-step criterion for m rollouts of k steps; `ramped` (m, k): the
        ramp has ended (no pose counts as settled while its command still moves)."""
        c = self.criterion
        vtol = (
            c.velocity_tol if c.velocity_tol is not None else c.position_tol / self.options.timestep
        )
        qvel = states[:, :, self._qvel_at : self._qvel_at + self.model.nv]
        ok: NDArray[np.bool_] = ramped & (np.max(np.abs(qvel), axis=2) <= vtol)
        if not (self.options.gravity or self.options.loaded):
            gap = np.max(np.abs(sensors[:, :, GAP_SLICE]), axis=2)
            track = np.max(np.abs(sensors[:, :, ENCODER_SLICE] - commands[:, None, :]), axis=2)
            ok &= (gap <= c.position_tol) & (track <= c.position_tol)
        return ok

    def _settle_from(
        self, start: Array, start_cmd: Array, cmd: Array, first: int, levels: IntArray
    ) -> tuple[Array, Array, IntArray]:
        """Roll start states (m, nstate), at rest under commands start_cmd (m, 6), with
        commands ramped to cmd (m, 6), until each settles.

        Returns the state (m, nstate) and sensordata (m, nsensordata) at the first settled
        step and the step counts (m,); `first` is the number of pose 0 in messages. Every
        pose's rounds end at the same step numbers, so its trajectory (MuJoCo restarts the
        solver's warm start at each round) does not depend on its batch.
        """
        m = cmd.shape[0]
        crit = self.criterion
        ramp = ramp_steps(start_cmd, cmd, crit.command_step)
        if np.any(ramp >= crit.max_steps):
            j = int(np.argmax(ramp >= crit.max_steps))
            move = float(np.max(np.abs(cmd[j] - start_cmd[j])))
            raise WorkspaceError(
                f"pose {first + j}: a move of {move:.3g} m takes {ramp[j]} steps at"
                f" {crit.command_step:g} m per step, beyond the {crit.max_steps} a pose may take"
            )
        state = start.copy()
        out_state = np.empty_like(state)
        out_sens = np.empty((m, self.model.nsensordata))
        steps = np.zeros(m, dtype=np.int64)
        active = np.arange(m)
        datas = self.datas if m > 1 else self.datas[:1]
        nstep = crit.first_chunk
        while active.size:
            self._clear_warnings()
            done = steps[active]
            st, sens = rollout.rollout(
                [self.models[k] for k in levels[active]],
                datas,
                state[active],
                ramp_controls(start_cmd[active], cmd[active], ramp[active], done, nstep),
                nstep=nstep,
                initial_warmstart=np.zeros((active.size, self.model.nv)),
            )
            expected = state[active, 0] + nstep * self.options.timestep
            stopped = np.abs(st[:, -1, 0] - expected) > 0.5 * self.options.timestep
            if np.any(stopped):
                j = first + int(active[np.argmax(stopped)])
                # MuJoCo warns on a bad qpos, qvel, qacc or control, and rollout stops that
                # pose (a bad state is also reset, which clears the warning): the clock not
                # at the end of the round is what is left of it. Checked first as it names
                # the pose (warnings are per thread, not per pose).
                raise SimulationError(
                    f"pose {j}: MuJoCo warning (NaN, Inf or huge qpos/qvel/qacc/ctrl) stopped"
                    " or reset the simulation"
                )
            self._raise_on_warning(
                f"settling poses {first + int(active[0])}..{first + int(active[-1])}"
            )
            t = done[:, None] + np.arange(1, nstep + 1)[None, :]
            ok = self._settled_mask(st, sens, cmd[active], t >= ramp[active, None])
            settled = np.any(ok, axis=1)
            at = np.argmax(ok, axis=1)
            rows = np.flatnonzero(settled)
            idx = active[rows]
            out_state[idx] = st[rows, at[rows]]
            out_sens[idx] = sens[rows, at[rows]]
            steps[idx] += at[rows] + 1
            pending = np.flatnonzero(~settled)
            state[active[pending]] = st[pending, -1]
            steps[active[pending]] += nstep
            active = active[pending]
            if active.size and steps[active[0]] >= crit.max_steps:
                j = int(active[0])
                raise ConvergenceError(
                    f"pose {first + j}: not settled after {steps[j]} steps ({active.size}"
                    f" poses unsettled; criterion {crit})"
                )
            nstep = crit.chunk
        return out_state, out_sens, steps

    def _true_poses(self, cmd: Array) -> FKResult:
        """The true machine's forward kinematics of commands (m, 6): what settling must reach."""
        return true_poses(self.platform.true, cmd)

    def _check_branch(self, cmd: Array, positions: Array, quaternions: Array, first: int) -> None:
        """SimulationError for the first pose settled at positions (m, 3), quaternions
        (m, 4) away from the FK of its command (m, 6). Poses whose true FK does not
        converge (near-singular commands) cannot be checked. With leg springs the legs
        stand longer than commanded (by the load): the FK is of their settled lengths."""
        R = quat_to_matrix(quaternions)
        if self.options.leg_stiffness is not None:
            cmd = true_displacements(self.platform.true, positions, R)
        fk = self._true_poses(cmd)
        dp = np.max(np.abs(positions - fk.positions), axis=1)
        dR = np.max(np.abs(R - fk.rotations), axis=(1, 2))
        bad = np.flatnonzero(((dp > _BRANCH_TOL) | (dR > _BRANCH_TOL)) & fk.ok)
        if bad.size:
            j = int(bad[0])
            raise SimulationError(
                f"pose {first + j}: the closed loops came to rest in another assembly mode,"
                f" {dp[j]:.3g} m from the forward kinematics of the command"
            )

    def settle(
        self,
        commands: ArrayLike,
        start: Start = "home",
        first: int = 0,
        keep_states: bool = True,
        levels: ArrayLike | None = None,
    ) -> Settled:
        """Settle each command (n, 6) [m]; the noise-free state at settling.

        start: "home" (every pose from the home keyframe, in parallel) or "sequential"
        (pose j from the state where pose j - 1 settled; pose 0 from home).
        first: the number of pose 0 in error messages (when settling part of a set).
        keep_states: keep the full MuJoCo states (Settled.states; else (n, 0)).
        levels: (n,) each pose's payload (an index into `payloads`); None: the first.
        """
        cmd = self.check_commands(commands, first)
        n = cmd.shape[0]
        level = np.zeros(n, dtype=np.int64) if levels is None else np.asarray(levels, np.int64)
        if level.shape != (n,) or np.any((level < 0) | (level >= len(self.models))):
            raise InputError(f"levels: expected {n} indices below {len(self.models)}")
        nstate = self.home_state.size
        out = allocate_settled(cmd, self.n_targets, nstate if keep_states else 0)
        if start == "home":
            for lo in range(0, n, self.batch):
                rows = slice(lo, min(n, lo + self.batch))
                c = cmd[rows]
                home = np.broadcast_to(self.home_state, (c.shape[0], nstate))
                ctrl = np.broadcast_to(self.home_ctrl, c.shape)
                state, sens, steps = self._settle_from(home, ctrl, c, first + lo, level[rows])
                pose = sens[:, PLATFORM_POS_SLICE], sens[:, PLATFORM_QUAT_SLICE]
                self._check_branch(c, *pose, first + lo)
                fill_settled(out, rows, sens, steps, state, keep_states)
        elif start == "sequential":
            state, previous = self.home_state[None], self.home_ctrl[None]
            for j in range(n):
                state, sens, steps = self._settle_from(
                    state, previous, cmd[j : j + 1], first + j, level[j : j + 1]
                )
                fill_settled(out, slice(j, j + 1), sens, steps, state, keep_states)
                previous = cmd[j : j + 1]
            self._check_branch(cmd, out.positions, out.quaternions, first)
        else:
            raise InputError(f"start: must be 'home' or 'sequential', got {start!r}")
        return out

    def settle_poses(
        self, positions: ArrayLike, quaternions: ArrayLike, start: Start = "home"
    ) -> Settled:
        """Settle target poses (n, 3) [m], (n, 4) wxyz commanded by nominal IK (see settle)."""
        return self.settle(self.nominal_commands(positions, quaternions), start)

    @property
    def frame(self) -> str:
        """The frame the tracker measures in: "tracker" (its own) or "base"."""
        return "base" if self.platform.frames is None else "tracker"

    def metadata(self) -> dict[str, Any]:
        """Provenance of this session (measuring frame, model options, settle criterion).

        Nothing about the hidden truth (its seed, error model, geometry or measuring
        frames): this goes into measurement files, which mirror what a real machine's
        data can carry.
        """
        return {
            "frame": self.frame,
            # The leg springs are hidden truth (a stiffness a file cannot know).
            "model_options": {
                k: list(v) if isinstance(v, tuple) else v  # as a JSON file reads back
                for k, v in asdict(self.options).items()
                if k != "leg_stiffness"
            },
            "settle_criterion": asdict(self.criterion),
        }

    def measure_settled(
        self,
        settled: Settled,
        tracker: TrackerModel,
        encoder: EncoderModel,
        seed: int,
    ) -> Measurements:
        """Draw sensor noise on a settled state (bench.sim.settled.measure_settled), with
        this session's metadata."""
        return measure_settled(settled, tracker, encoder, seed, self.metadata())

    def measure(
        self,
        positions: ArrayLike,
        quaternions: ArrayLike,
        tracker: TrackerModel,
        encoder: EncoderModel,
        seed: int,
        start: Start = "home",
    ) -> Measurements:
        """Settle target poses and measure them (see settle and measure_settled)."""
        return self.measure_settled(
            self.settle_poses(positions, quaternions, start), tracker, encoder, seed
        )
