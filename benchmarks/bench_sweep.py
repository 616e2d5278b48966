"""Sweep throughput: trials per second, serial and on all local cores, in the same run.

    python benchmarks/bench_sweep.py [--trials 80] [--workers N] [--repeat K]
                                     [--real-machine] [--points] [--architecture pus|rss]

4 noise levels (1-100 um) x --trials (320 trials by default), 60 poses, analytic scenes.
Both runs do the same trials (same seed) into fresh folders, and their tables are
checked to be identical, so the speed-up is of the same work. Each run is timed as a
user sees it: building the executor (the local pool's worker start-up), the scenes, the
trials, the table and closing the pool; the serial run first, in a process that has
imported everything already, so start-up counts against the pool only. Parallel
efficiency = speed-up / workers (target: >= 0.8 on 2 cores at 320 trials). The local
executor forks its workers where it can (a spawned one imports numpy, scipy, mujoco and
calib again: 0.95 s of CPU) and computes in this process too
(bench.sweep.executors.LocalExecutor). Both runs pin their BLAS pools as the command line
does, in the default environment; the recording is not written (the same serial step in
both; `bench sweep` writes it after the trials).
Best of K repeats each (a shared machine: the fastest repeat is the least disturbed).
`--real-machine` times the sweep of `bench sweep --model 48 --frame tracker --scale-error
0.01` instead (frames identified, the paper's method registering them in alternation);
`--points` that of a laser tracker with three reflectors (`--tracker points --targets 3`,
GLS alone); `--architecture pus|rss` that of the reference PUS (54) or RSS (66) machine
in the base frame (GLS and the paper's per-chain method), levels 1-30 um (at 100 um the
paper's method does not always converge on these machines).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.common.threads import pin_threads
from bench.sweep.executors import Executor, LocalExecutor, SerialExecutor
from bench.sweep.experiment import SweepConfig, log_levels, run_sweep
from calib.mechanism.chains.kinds import DEFAULT_MODELS


def _no_recording(*_: object) -> None:
    """The recording is left out of both timings (see the module docstring)."""


def _timed(config: SweepConfig, folder: Path, workers: int | None) -> float:
    """Wall time [s] of one sweep into `folder`, from building the executor to closing it
    (serial for workers None, else a local executor of `workers` processes)."""
    t0 = time.perf_counter()
    ex: Executor = SerialExecutor() if workers is None else LocalExecutor(workers)
    try:
        run_sweep(config, folder, ex, record=_no_recording)
    finally:
        ex.close()
    return time.perf_counter() - t0


def main() -> int:
    pin_threads()  # as the command line does
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=80, help="trials per level (4 levels)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--real-machine", action="store_true")
    parser.add_argument("--points", action="store_true")
    parser.add_argument("--architecture", choices=("ups", "pus", "rss"), default="ups")
    args = parser.parse_args()
    real: dict[str, Any] = {}
    top = 1e-4
    if args.architecture != "ups":
        kind = args.architecture.upper()
        real, top = {"architecture": kind, "model": DEFAULT_MODELS[kind]}, 3e-5
    if args.real_machine:
        real = {"model": 48, "frame": "tracker", "scale_sigma": 0.01}
    if args.points:
        real = {**real, "tracker": "points", "targets": 3, "frame": "tracker"}
    config = SweepConfig(
        sigma_positions=log_levels(1e-6, top, 4),
        trials=args.trials,
        poses=(60,),
        simulator="analytic",
        **real,
    )
    total = len(config.trial_keys())
    serial = parallel = float("inf")
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            s_dir, l_dir = Path(tmp) / f"serial{k}", Path(tmp) / f"local{k}"
            serial = min(serial, _timed(config, s_dir, None))
            parallel = min(parallel, _timed(config, l_dir, args.workers))
            same &= (s_dir / "sweep.csv").read_bytes() == (l_dir / "sweep.csv").read_bytes()
    what = ", model 48 in the tracker frame" if args.real_machine else ""
    methods = " + ".join(config.estimators)
    if args.points:
        what += ", 3 reflectors"
    if args.architecture != "ups":
        what += f", {config.architecture} {config.model}"
    speedup = serial / parallel
    print(f"{total} trials (4 levels x {args.trials}, 60 poses, {methods} each{what})")
    print(f"best of {args.repeat}, each from building the executor to closing it")
    print(f"serial:              {total / serial:8.2f} trials/s  ({serial:.2f} s)")
    print(f"local x{args.workers} processes: {total / parallel:8.2f} trials/s  ({parallel:.2f} s)")
    print(
        f"speed-up: {speedup:.2f}x, parallel efficiency {speedup / args.workers:.2f}"
        f" (target >= 0.8); tables identical: {same}"
    )
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
