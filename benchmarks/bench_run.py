"""Wall time of the default `python -m bench run`, split by phase, against the 5 s target.

    python benchmarks/bench_run.py [--repeat K]

Each measurement runs in a fresh interpreter so the imports are cold as for a user:
  - baseline: `python -c pass` (the interpreter itself);
  - split: imports of the bench core (numpy, scipy, mujoco, calib, bench) and of rerun
    timed separately, then the default experiment's own phases (simulation including the
    model build, identification, validation (a), logging and file output);
  - total: the command line end to end, as the README runs it, and the same for the
    real-machine rehearsal (REAL_MACHINE: leg scales, tracker in its own frame) and for
    a laser tracker with three reflectors (POINTS).
Everything runs in the default environment: the bench pins its BLAS pools itself
(bench.common.threads), the split below as its command line does.
The best of K repeats is reported (the machine is shared; the minimum is the least noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 5.0
# The real-machine rehearsal: 48 parameters, frames identified, 1 % hidden scale errors.
REAL_MACHINE = ["--model", "48", "--frame", "tracker", "--scale-error", "0.01"]
POINTS = [*REAL_MACHINE, "--tracker", "points", "--targets", "3"]

_SPLIT = """
import json, sys, time
t0 = time.perf_counter()
import bench.cli, bench.run.experiment
t1 = time.perf_counter()
import bench.recording
t2 = time.perf_counter()
from bench.common.threads import pin_threads
pin_threads()
from pathlib import Path
from bench.run.experiment import run_experiment
from bench.run.config import RunConfig
r = run_experiment(RunConfig(recording=Path(sys.argv[1]) / "run.rrd"))
t = r.timings
print(json.dumps({"imports (core)": t1 - t0, "imports (rerun)": t2 - t1,
                  "simulation": t.simulation, "identification": t.identification,
                  "validation (a)": t.validation, "logging + files": t.logging}))
"""


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def _wall(argv: list[str], cwd: Path) -> float:
    start = time.perf_counter()
    subprocess.run(argv, cwd=cwd, env=_env(), check=True, capture_output=True)
    return time.perf_counter() - start


def _split(cwd: Path) -> dict[str, float]:
    proc = subprocess.run(
        [sys.executable, "-c", _SPLIT, str(cwd)],
        cwd=cwd,
        env=_env(),
        check=True,
        capture_output=True,
        text=True,
    )
    out: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        baseline = min(_wall([sys.executable, "-c", "pass"], cwd) for _ in range(args.repeat))
        splits = [_split(cwd) for _ in range(args.repeat)]
        split = {k: min(s[k] for s in splits) for k in splits[0]}
        command = [sys.executable, "-m", "bench", "run", "--save", "recordings/r.rrd"]
        total = min(_wall(command, cwd) for _ in range(args.repeat))
        real = min(_wall(command + REAL_MACHINE, cwd) for _ in range(args.repeat))
        points = min(_wall(command + POINTS, cwd) for _ in range(args.repeat))
    print(f"default `python -m bench run`, best of {args.repeat} (fresh interpreter each)")
    print(f"  {'interpreter start-up (baseline)':<34}{baseline:8.3f} s")
    for name, seconds in split.items():
        print(f"  {name:<34}{seconds:8.3f} s")
    parts = baseline + sum(split.values())
    print(f"  {'sum of the parts':<34}{parts:8.3f} s")
    print(f"  {'end to end (command line)':<34}{total:8.3f} s")
    print(f"  end to end / interpreter start-up: {total / baseline:.1f}x")
    print(f"  {'real machine: ' + ' '.join(REAL_MACHINE):<34}")
    print(f"  {'  end to end (command line)':<34}{real:8.3f} s")
    print(f"  {'points: ' + ' '.join(POINTS[-4:]):<34}")
    print(f"  {'  end to end (command line)':<34}{points:8.3f} s")
    verdict = "within" if total <= TARGET_S else "OVER"
    print(f"  end to end / target {TARGET_S:g} s: {total / TARGET_S:.2f} ({verdict} target)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
