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
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.bench_identify_scale import measure, write_data  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,100000")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    python = sys.executable
    print(f"{'poses':>8} {'validate [s]':>13} {'MB':>7} {'report [s]':>11} {'MB':>7} "
          f"{'time ratio':>11} {'memory ratio':>13} {'rrd MB':>7}")  # fmt: skip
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
            t_v, m_v = measure(validate, args.repeat)
            t_r, m_r = measure(report, args.repeat)
            size = rrd.stat().st_size / 1e6
            print(
                f"{n:>8} {t_v:>13.2f} {m_v:>7.0f} {t_r:>11.2f} {m_r:>7.0f} "
                f"{t_r / t_v:>11.2f} {m_r / m_v:>13.2f} {size:>7.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
