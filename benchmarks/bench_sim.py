"""Throughput and scale of the virtual bench: poses settled and measured per second, memory.

    python benchmarks/bench_sim.py [--poses N] [--threads T] [--seed S] [--repeat K]
                                   [--sizes 1,10,100,1000,10000,100000] [--raw-max 10000]

Each rate times what a session does for a pose: nominal IK commands, stroke check, the
command ramp and servo rollout with the settle criterion checked at every step, the
assembly-mode check, sensor reads and noise (Session.measure); the model build is timed
apart. Two criteria: the default (1e-13 m, the noise-free fidelity bar) and
SettleCriterion.for_noise (1e-3 of the tracker sigma); then the sequential (path) mode,
a real machine (1 % leg-scale errors, the tracker in its own frame: gear 1/s actuators
and referenced frame sensors), the gravity-off fidelity and the gravity-on floor with its
compliance bound.

Baselines, in the same run on the same poses: raw MuJoCo doing the same number of steps
per pose as the session took on average, with nothing checked: mj_step in a Python loop
on one thread (reset to home, set the command, step), and mujoco.rollout of all poses on
the same threads (C, no criterion, no ramp). The ratios say what share of raw stepping
ends up in settled poses.

Scale (--sizes): each size runs in its own process (peak RSS is per process; on Linux
glibc the heap is trimmed and the peak reset after set-up, through /proc/self/clear_refs;
set-up: the interpreter, imports, model and the sampled commands), on the poses of
`bench run` (its calibration workspace and 3 mm joint errors): time and peak memory of
Session.settle with the states not kept, then measure_settled, and beside it, up to
--raw-max poses, one raw rollout of all poses keeping every step (what the bench held
before it settled in batches). KB/pose: the peak above set-up per pose.
Every rate is the best of K repeats: the machine is shared, and the fastest repeat is the
one least disturbed (the same rule for the baselines and for the poses).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common.threads import pin_threads
from bench.sim.fidelity import gravity_floor, ik_residuals
from bench.sim.real import HiddenErrors, HiddenFrames, RealPlatform
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.session import Session, SettleCriterion, Start
from bench.sim.workspace import Workspace
from calib.mechanism.design import default_design

Array = np.ndarray
ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from bench.common.threads import pin_threads
pin_threads()
import numpy as np
from mujoco import rollout
from bench.sim.real import HiddenErrors, RealPlatform
from bench.run.config import CALIBRATION_WORKSPACE, DEFAULT_JOINT_SIGMA
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.session import Session
from calib.mechanism.design import default_design
n, mode, threads, seed, nstep = (int(a) if a.isdigit() else a for a in sys.argv[2:7])
nominal = default_design()
real = RealPlatform.from_seed(nominal, seed, HiddenErrors(DEFAULT_JOINT_SIGMA))
session = Session(real, threads=threads)
p, q = CALIBRATION_WORKSPACE.sample(nominal, n, np.random.default_rng(seed))
commands = session.nominal_commands(p, q)
def rss(field):
    for line in open("/proc/self/status"):
        if line.startswith(field):
            return int(line.split()[1]) / 1024
import ctypes, gc
gc.collect()
ctypes.CDLL("libc.so.6").malloc_trim(0)  # freed set-up temporaries leave the RSS
setup = rss("VmRSS:")
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # the peak (VmHWM) counts from here, not from the imports' transients
t0 = time.perf_counter()
if mode == "session":
    settled = session.settle(commands, keep_states=False)
    session.measure_settled(settled, TrackerModel(), EncoderModel(), seed)
    steps = float(settled.steps.mean())
else:  # one rollout of every pose, every step kept, the command as a step
    m = session.model
    home = np.tile(session.home_state, (n, 1))
    rollout.rollout(m, session.datas, home, commands[:, None, :], nstep=nstep)
    steps = float(nstep)
dt = time.perf_counter() - t0
peak = rss("VmHWM:")
print(json.dumps({"time": dt, "peak_mb": peak, "setup_mb": setup, "steps": steps}))
"""


def raw_step_rate(session: Session, steps: int, repeat: int) -> float:
    """mj_step calls per second on one thread, moving from home to a command (best of K)."""
    model = session.model
    data = mujoco.MjData(model)
    best = 0.0
    for _ in range(repeat):
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        data.ctrl[:] += 0.01
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best = max(best, steps / (time.perf_counter() - start))
    return best


def raw_loop_rate(session: Session, commands: Array, steps: int, repeat: int) -> float:
    """Poses per second of a Python loop of mj_step, `steps` per pose, one thread."""
    model = session.model
    data = mujoco.MjData(model)
    key = model.key("home").id
    best = 0.0
    for _ in range(repeat):
        start = time.perf_counter()
        for c in commands:
            mujoco.mj_resetDataKeyframe(model, data, key)
            data.ctrl[:] = c
            for _ in range(steps):
                mujoco.mj_step(model, data)
        best = max(best, len(commands) / (time.perf_counter() - start))
    return best


def raw_rollout_rate(session: Session, commands: Array, steps: int, repeat: int) -> float:
    """Poses per second of one mujoco.rollout of every pose, `steps` each, session threads."""
    home = np.tile(session.home_state, (len(commands), 1))
    best = 0.0
    for _ in range(repeat):
        start = time.perf_counter()
        rollout.rollout(session.model, session.datas, home, commands[:, None, :], nstep=steps)
        best = max(best, len(commands) / (time.perf_counter() - start))
    return best


def timed(
    session: Session, p: Array, q: Array, seed: int, repeat: int, start: Start = "home"
) -> tuple[float, float, float]:
    """(poses/s best of K, mean steps/pose, max |IK_true - encoder| [m]) of a measured set."""
    tracker, encoder = TrackerModel(), EncoderModel()
    elapsed = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        session.measure(p, q, tracker, encoder, seed=seed, start=start)
        elapsed = min(elapsed, time.perf_counter() - t0)
    settled = session.settle_poses(p, q, start)  # untimed: the noise-free truth of the run
    fidelity = float(np.max(np.abs(ik_residuals(session.platform.true, settled))))
    return len(p) / elapsed, float(settled.steps.mean()), fidelity


def _child(n: int, mode: str, threads: int, seed: int, nstep: int) -> dict[str, float] | None:
    argv = [str(ROOT), str(n), mode, str(threads), str(seed), str(nstep)]
    proc = subprocess.run([sys.executable, "-c", CHILD, *argv], capture_output=True, text=True)
    if proc.returncode != 0:
        print(proc.stderr.strip().splitlines()[-1], file=sys.stderr)
        return None
    out: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def scale_table(sizes: list[int], raw_max: int, threads: int, seed: int) -> list[str]:
    """The scaling rows: session beside one raw rollout keeping every step, per size."""
    lines = [
        f"{'':>8} {'session (batches, states not kept)':^43} | {'one raw rollout, all steps':^26}",
        f"{'poses':>8} {'time [s]':>9} {'poses/s':>8} {'set-up MB':>10} {'peak MB':>8}"
        f" {'KB/pose':>7} | {'time [s]':>9} {'peak MB':>8} {'KB/pose':>7}",
    ]
    for n in sizes:
        s = _child(n, "session", threads, seed, 0)
        if s is None:
            lines.append(f"{n:>8} failed")
            continue
        # Per pose only where the poses, not the ~10 MB of batch buffers, dominate.
        per = f"{(s['peak_mb'] - s['setup_mb']) * 1024 / n:7.2f}" if n >= 10000 else f"{'-':>7}"
        line = (
            f"{n:>8} {s['time']:9.3f} {n / s['time']:8.0f} {s['setup_mb']:10.0f}"
            f" {s['peak_mb']:8.0f} {per}"
        )
        if n <= raw_max:
            r = _child(n, "raw", threads, seed, math.ceil(s["steps"]))
            if r is not None:
                raw_per = (r["peak_mb"] - r["setup_mb"]) * 1024 / n
                line += f" | {r['time']:9.3f} {r['peak_mb']:8.0f} {raw_per:7.1f}"
        lines.append(line)
    return lines


def main() -> None:
    pin_threads()  # as the command line does: BLAS sized for small matrices
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--poses", type=int, default=4000)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--sizes", default="1,10,100,1000,10000,100000")
    parser.add_argument("--raw-max", type=int, default=10000)
    args = parser.parse_args()

    real = RealPlatform.from_seed(default_design(), args.seed)
    t0 = time.perf_counter()
    session = Session(real, threads=args.threads)
    build = time.perf_counter() - t0
    noise = SettleCriterion.for_noise(TrackerModel(), EncoderModel())
    noisy = Session(real, criterion=noise, threads=args.threads)
    p, q = Workspace().sample(real.nominal, args.poses, np.random.default_rng(args.seed))
    session.settle_poses(p[:50], q[:50])  # warm-up: caches, allocator
    raw = raw_step_rate(session, 20000, args.repeat)
    rows = [
        ("poses measured, threads, repeats", f"{args.poses}, {args.threads}, {args.repeat}"),
        ("model build + home check [ms]", f"{build * 1e3:.1f}"),
        ("raw mj_step per second (1 thread)", f"{raw:.0f}"),
    ]
    default_steps = default_rate = 0.0
    for label, sess in (
        ("default 1e-13 m", session),
        (f"for_noise {noise.position_tol:g} m", noisy),
    ):
        rate, steps, fidelity = timed(sess, p, q, args.seed, args.repeat)
        default_steps, default_rate = default_steps or steps, default_rate or rate
        ratio = rate * steps / (raw * args.threads)
        rows += [
            (f"[{label}] poses per second", f"{rate:.0f}  (target >= 1000)"),
            (f"[{label}] steps per pose (mean)", f"{steps:.1f}"),
            (f"[{label}] ratio to raw stepping x threads", f"{ratio:.2f}"),
            (f"[{label}] max |IK_true - encoder| [m]", f"{fidelity:.2e}"),
        ]
    commands = session.nominal_commands(p, q)
    steps = math.ceil(default_steps)
    loop = raw_loop_rate(session, commands[: min(500, args.poses)], steps, args.repeat)
    batch = raw_rollout_rate(session, commands, steps, args.repeat)
    rows += [
        (
            f"[baseline] mj_step loop, {steps} steps, 1 thread: poses/s",
            f"{loop:.0f}  (default session: {default_rate / loop:.2f}x)",
        ),
        (
            f"[baseline] one rollout, {steps} steps, {args.threads} threads: poses/s",
            f"{batch:.0f}  (default session: {default_rate / batch:.2f}x)",
        ),
    ]
    frames = HiddenFrames().draw(real.nominal, np.random.default_rng(args.seed))
    errors = HiddenErrors(scale_sigma=0.01)
    machine = RealPlatform.from_seed(real.nominal, args.seed, errors, frames)
    rate, steps_real, fidelity = timed(
        Session(machine, threads=args.threads), p, q, args.seed, args.repeat
    )
    rows += [
        ("[real machine] poses per second", f"{rate:.0f}"),
        ("[real machine] steps per pose (mean)", f"{steps_real:.1f}"),
        ("[real machine] max |IK_true - encoder| [m]", f"{fidelity:.2e}"),
    ]
    n_path = min(200, args.poses)
    rate, steps_path, fidelity = timed(
        session, p[:n_path], q[:n_path], args.seed, args.repeat, "sequential"
    )
    rows += [
        ("[sequential, 1 thread] poses per second", f"{rate:.0f}"),
        ("[sequential] steps per pose (mean)", f"{steps_path:.1f}"),
        ("[sequential] max |IK_true - encoder| [m]", f"{fidelity:.2e}"),
    ]
    floor = gravity_floor(real, n=100, seed=args.seed)
    rows += [
        ("gravity-on floor [m]", f"{floor.measured:.2e}"),
        ("gravity-on compliance bound [m]", f"{floor.predicted:.2e}"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    if sizes:
        print(f"\nscale: bench run's workspace, {args.threads} threads")
        for line in scale_table(sizes, args.raw_max, args.threads, args.seed):
            print(line)


if __name__ == "__main__":
    main()
