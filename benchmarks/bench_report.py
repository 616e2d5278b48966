"""`python -m bench report` on many poses beside `python -m calib validate` on the same data.

    python benchmarks/bench_report.py [--sizes 1000,100000] [--repeat 1]

Each size gets a CSV of simulated poses (base frame, model 36, noise in the sidecar;
benchmarks/bench_identify_scale.write_data) and its identification (not timed). Then,
timed as whole processes (best of `repeat`; peak RSS from `os.wait4`): the baseline
`calib validate --geometry R --measurements CSV --nominal N` (the before/after figures of
the same poses) and `bench report --nominal N --result R --measurements CSV --save
report.rrd`, which evaluates the same two geometries and logs every pose by columns.
Target: 1e5 poses in at most 30 s with memory bounded (a few times validate's).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_identify_scale import write_data  # noqa: E402


def measure(cmd: list[str], repeat: int) -> tuple[float, float, float]:
    """Best wall time [s], its CPU time (user + system) [s] and the largest peak RSS [MB]
    of `repeat` runs of `cmd` (the CPU time says more on a shared, loaded machine)."""
    best, cpu, peak = float("inf"), 0.0, 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        elapsed = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            assert proc.stderr is not None
            raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stderr.read().decode()}")
        if elapsed < best:
            best, cpu = elapsed, usage.ru_utime + usage.ru_stime
        peak = max(peak, usage.ru_maxrss / 1024)
    return best, cpu, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,100000")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    python = sys.executable
    print(f"{'poses':>8} {'validate [s]':>13} {'cpu':>6} {'MB':>6} {'report [s]':>11} "
          f"{'cpu':>6} {'MB':>6} {'time ratio':>11} {'cpu ratio':>10} {'memory ratio':>13} "
          f"{'rrd MB':>7}")  # fmt: skip
    for n in (int(s) for s in args.sizes.split(",")):
        with tempfile.TemporaryDirectory(prefix="hexbench-report-") as tmp:
            folder = Path(tmp)
            csv = write_data(n, folder)
            nominal, result, rrd = folder / "nominal.json", folder / "r.json", folder / "r.rrd"
            subprocess.run(
                [python, "-m", "calib", "identify", "--nominal", str(nominal),
                 "--measurements", str(csv), "--out", str(result)],
                cwd=ROOT, check=True, capture_output=True,
            )  # fmt: skip
            validate = [python, "-m", "calib", "validate", "--geometry", str(result),
                        "--measurements", str(csv), "--nominal", str(nominal)]  # fmt: skip
            report = [python, "-m", "bench", "report", "--nominal", str(nominal), "--result",
                      str(result), "--measurements", str(csv), "--save", str(rrd)]  # fmt: skip
            t_v, c_v, m_v = measure(validate, args.repeat)
            t_r, c_r, m_r = measure(report, args.repeat)
            size = rrd.stat().st_size / 1e6
            print(f"{n:>8} {t_v:>13.2f} {c_v:>6.1f} {m_v:>6.0f} {t_r:>11.2f} {c_r:>6.1f} "
                  f"{m_r:>6.0f} {t_r / t_v:>11.2f} {c_r / c_v:>10.2f} {m_r / m_v:>13.2f} "
                  f"{size:>7.1f}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
