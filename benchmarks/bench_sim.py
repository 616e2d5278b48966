"""Throughput of the virtual bench: poses settled and measured per second.

    python benchmarks/bench_sim.py [--poses N] [--threads T] [--seed S]

Prints poses/s beside the raw mj_step rate of the same model (single thread, same run),
steps per pose, the gravity-off fidelity and the gravity-on floor.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from bench.fidelity import gravity_floor, ik_residuals
from bench.real import RealPlatform
from bench.sensors import EncoderModel, TrackerModel
from bench.session import Session
from bench.workspace import Workspace
from calib.geometry import default_design


def raw_step_rate(session: Session, steps: int) -> float:
    """mj_step calls per second on one thread, moving from home to a command."""
    model = session.model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[:] += 0.01
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--poses", type=int, default=4000)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    real = RealPlatform.from_seed(default_design(), args.seed)
    session = Session(real, threads=args.threads)
    p, q = Workspace().sample(real.nominal, args.poses, np.random.default_rng(args.seed))
    session.settle_poses(p[:50], q[:50])  # warm-up: thread pool, caches
    start = time.perf_counter()
    m = session.measure(p, q, TrackerModel(), EncoderModel(), seed=args.seed)
    elapsed = time.perf_counter() - start
    settled = session.settle_poses(p[:500], q[:500])
    fidelity = float(np.max(np.abs(ik_residuals(real.true, settled))))
    steps = raw_step_rate(session, 20000)
    floor = gravity_floor(real, n=100, seed=args.seed)
    ideal = steps * args.threads / settled.steps.mean()
    rows = [
        ("poses measured", f"{len(m)}"),
        ("threads", f"{args.threads}"),
        ("poses per second", f"{len(m) / elapsed:.0f}"),
        ("raw mj_step per second (1 thread)", f"{steps:.0f}"),
        ("steps per pose (mean / max)", f"{settled.steps.mean():.1f} / {settled.steps.max()}"),
        ("ideal poses/s at raw rate x threads", f"{ideal:.0f}"),
        ("gravity-off max |IK_true - encoder| [m]", f"{fidelity:.2e}"),
        ("gravity-on floor [m]", f"{floor.measured:.2e}"),
        ("gravity-on compliance bound [m]", f"{floor.predicted:.2e}"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")


if __name__ == "__main__":
    main()
