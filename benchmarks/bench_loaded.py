"""Poses per second of the loaded bench (payload and leg springs) against today's rigid one.

    python benchmarks/bench_loaded.py [--poses N] [--repeat K] [--payload KG]
                                      [--leg-stiffness N_PER_M] [--levels 0,0.5,1]

Both sessions settle the same commands of `bench run`'s calibration workspace on the same
machine (3 mm joint errors, seed 0) to the default criterion, from home, on two threads:
the rigid machine without gravity (today's default), and the machine of `bench run
--payload KG --leg-stiffness N_PER_M --payload-levels ...` (bench.run.terms.run_options:
springs, payload body, loaded armature, 5 ms step), the levels cycled over the poses.
Printed: poses per second (best of K repeats: the machine is shared, the fastest is the
least disturbed),
mean settle steps, and the ratio of the rigid machine's rate to the loaded one's (the
target is at most 1.5), by the wall clock and by CPU time (both threads; less disturbed by
other work on a shared machine), with its parts: the settle steps' ratio and the CPU
time per step's.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common.threads import pin_threads
from bench.run.config import CALIBRATION_WORKSPACE, DEFAULT_JOINT_SIGMA, RunConfig
from bench.run.terms import run_options
from bench.sim.real import HiddenErrors, RealPlatform
from bench.sim.session import Session
from calib.mechanism.design import default_design
from mjcf.options import ModelOptions


def _time(session: Session, commands: np.ndarray, levels: object) -> tuple[float, float, float]:
    """Wall-clock and CPU seconds (all threads) of one settle, and its mean settle steps."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = session.settle(commands, keep_states=False, levels=levels)  # type: ignore[arg-type]
    return time.perf_counter() - wall, time.process_time() - cpu, float(out.steps.mean())


def _line(name: str, n: int, wall: float, cpu: float, steps: float) -> str:
    return (
        f"{name:<44} {n / wall:8.1f} poses/s wall, {n / cpu:8.1f} poses per CPU s,"
        f" {steps:5.1f} steps/pose, {1e6 * cpu / (n * steps):6.2f} CPU us/step"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=512)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--payload", type=float, default=50.0)
    parser.add_argument("--leg-stiffness", type=float, default=5e7)
    parser.add_argument("--levels", default="0,0.5,1")
    args = parser.parse_args()
    pin_threads()
    nominal = default_design()
    platform = RealPlatform.from_seed(nominal, 0, HiddenErrors(joint_sigma=DEFAULT_JOINT_SIGMA))
    p, q = CALIBRATION_WORKSPACE.sample(nominal, args.poses, np.random.default_rng(1))
    config = RunConfig(
        payload=args.payload,
        leg_stiffness=args.leg_stiffness,
        payload_levels=tuple(float(v) for v in args.levels.split(",")),
        recording=None,
    )
    rigid = Session(platform, ModelOptions())
    loaded = Session(platform, run_options(config, platform.true), payloads=config.loading.masses)
    commands = rigid.nominal_commands(p, q)
    # The repeats interleaved, rigid then loaded: on a shared machine a load that comes and
    # goes then falls on both alike; the best of each (the least disturbed) is kept.
    rigid_runs, loaded_runs = [], []
    levels = config.loading.pose_levels(args.poses)
    for _ in range(args.repeat):
        rigid_runs.append(_time(rigid, commands, None))
        loaded_runs.append(_time(loaded, commands, levels))
    (bw, bc, bs), (lw, lc, ls) = (
        (min(r[0] for r in runs), min(r[1] for r in runs), runs[0][2])
        for runs in (rigid_runs, loaded_runs)
    )
    n = args.poses
    print(f"{n} poses, best of {args.repeat} (repeats interleaved)")
    print(_line("rigid, gravity off:", n, bw, bc, bs))
    label = f"payload {args.payload:g} kg, k {args.leg_stiffness:g} N/m, levels {args.levels}:"
    print(_line(label, n, lw, lc, ls))
    print(
        f"ratio (rigid rate / loaded rate): {lw / bw:.2f} wall, {lc / bc:.2f} CPU"
        f" (target <= 1.5); steps {ls / bs:.2f}, CPU per step {lc * bs / (bc * ls):.2f}"
    )


if __name__ == "__main__":
    main()
