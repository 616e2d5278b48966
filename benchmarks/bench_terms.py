"""GLS with the three non-geometric terms against plain model-48 GLS, in the same run.

    python benchmarks/bench_terms.py [--poses 100000] [--repeats 5]

One process simulates the poses of each path (base frame, model 48, 10 um / 50 urad /
1 um noise, a 4 K warm-up, random approach directions, payloads 0..1 of 200 kg; the
terms planted for the second), then runs the chunked GLS `--repeats` times, the two
paths alternated: plain (calib.estimation.gls_large) and with thermal, backlash and
compliance (calib.estimation.terms_large). Time: the median over the repeats of the CPU
time (one BLAS thread, so it is the work
done, which other jobs on a shared machine disturb far less than the wall time; the wall
time's median is printed beside it). Memory: the peak of the numpy allocations traced
(tracemalloc) during one more GLS, less the residuals it returns (n x 6 doubles, the size
of the data), at n and at n / 4 poses: independent of n when the two agree. Prints the
ratios terms / plain (target: time within 1.5x).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, statistics, sys, time, tracemalloc
sys.path.insert(0, sys.argv[3])
import numpy as np
from calib.threads import pin_blas_threads
pin_blas_threads()
from calib.estimation.gls import identify_gls
from calib.estimation.terms_gls import TermModel
from calib.estimation.terms_large import identify_gls_terms_large
from calib.mechanism.design import default_design
from calib.observations.noise import PoseNoise
from tests.terms_data import SETTINGS, covariates, noisy, planted, term_campaign
from tests.tracker_data import perturbed, poses
n, repeats = int(sys.argv[1]), int(sys.argv[2])
nominal = default_design()
noise = PoseNoise(1e-5, 5e-5, 1e-6)
tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
data = {}
for path in ("plain", "terms"):
    rng = np.random.default_rng(0)
    truth = perturbed(nominal, 48, rng)
    p, R = poses(nominal, n, rng)
    terms = planted(nominal, rng) if path == "terms" else {}
    data[path] = noisy(term_campaign(truth, terms, p, R, covariates(n, rng)), noise, rng)
    del p, R
def fit(path):
    if path == "terms":
        return identify_gls_terms_large(nominal, data[path], 48, noise, tm)
    return identify_gls(nominal, data[path], 48, noise, chunk=4096)
out = {path: {"cpu": [], "wall": []} for path in data}
for _ in range(repeats):  # alternated: a change of the machine's load hits both paths
    for path in data:
        t0, c0 = time.perf_counter(), time.process_time()
        r = fit(path)
        out[path]["cpu"].append(time.process_time() - c0)
        out[path]["wall"].append(time.perf_counter() - t0)
        out[path]["iterations"] = r.iterations
for path in data:
    tracemalloc.start()
    r = fit(path)
    out[path]["work_mb"] = (tracemalloc.get_traced_memory()[1] - r.residuals.nbytes) / 2**20
    tracemalloc.stop()
    out[path]["iterations"] = r.iterations
print(json.dumps(out))
"""


def _child(n: int, repeats: int) -> dict[str, dict[str, object]]:
    run = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(repeats), str(ROOT)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    out: dict[str, dict[str, object]] = json.loads(run.stdout.strip().splitlines()[-1])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    n = args.poses
    out, small = _child(n, args.repeats), _child(n // 4, 0)
    med = {
        path: {k: statistics.median(o[k]) for k in ("cpu", "wall")}  # type: ignore[arg-type]
        for path, o in out.items()
    }
    for path, o in out.items():
        print(
            f"{path:>6}: {n} poses, CPU {med[path]['cpu']:.2f} s, wall {med[path]['wall']:.2f} s "
            f"(medians of {args.repeats}; {o['iterations']} iterations); working memory "
            f"{o['work_mb']:.1f} MB ({small[path]['work_mb']:.1f} MB at {n // 4} poses)"
        )
    ratio = med["terms"]["cpu"] / med["plain"]["cpu"]
    wall = med["terms"]["wall"] / med["plain"]["wall"]
    memory = float(out["terms"]["work_mb"]) / float(out["plain"]["work_mb"])  # type: ignore[arg-type]
    print(f"time ratio terms/plain: {ratio:.2f} CPU, {wall:.2f} wall (target <= 1.5)")
    print(f"working-memory ratio terms/plain: {memory:.2f}")


if __name__ == "__main__":
    main()
