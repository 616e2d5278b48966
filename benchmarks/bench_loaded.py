"""Poses per second of the loaded bench (payload and leg springs) against today's rigid one.

    python benchmarks/bench_loaded.py [--poses N] [--repeat K] [--payload KG]
                                      [--leg-stiffness N_PER_M] [--levels 0,0.5,1]

Both sessions settle the same commands of `bench run`'s calibration workspace on the same
machine (3 mm joint errors, seed 0) to the default criterion, from home, on two threads:
the rigid machine without gravity (today's default), and the machine of `bench run
--payload KG --leg-stiffness N_PER_M --payload-levels ...` (bench.run.terms.run_options:
springs, payload body, loaded armature), the levels cycled over the poses. Printed: poses
per second (best of K repeats: the machine is shared, the fastest is the least disturbed),
mean settle steps, and the ratio of the rigid machine's rate to the loaded one's (the
target is at most 1.5).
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


def _rate(
    session: Session, commands: np.ndarray, levels: object, repeat: int
) -> tuple[float, float]:
    """Best poses per second over `repeat` settles, and the mean settle steps."""
    best = 0.0
    steps = 0.0
    for _ in range(repeat):
        t = time.perf_counter()
        out = session.settle(commands, keep_states=False, levels=levels)  # type: ignore[arg-type]
        best = max(best, commands.shape[0] / (time.perf_counter() - t))
        steps = float(out.steps.mean())
    return best, steps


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
    base, base_steps = _rate(rigid, commands, None, args.repeat)
    rate, steps = _rate(loaded, commands, config.loading.pose_levels(args.poses), args.repeat)
    print(f"{args.poses} poses, best of {args.repeat}")
    print(f"rigid, gravity off:            {base:9.1f} poses/s, {base_steps:6.1f} steps/pose")
    print(
        f"payload {args.payload:g} kg, k {args.leg_stiffness:g} N/m, levels {args.levels}: "
        f"{rate:9.1f} poses/s, {steps:6.1f} steps/pose"
    )
    print(f"ratio (rigid rate / loaded rate): {base / rate:.2f} (target <= 1.5)")


if __name__ == "__main__":
    main()
