"""GLS with the three non-geometric terms against plain model-48 GLS, in the same run.

    python benchmarks/bench_terms.py [--poses 100000]

Each path runs in its own process (peak RSS is per process): it simulates the poses (base
frame, model 48, 10 um / 50 urad / 1 um noise, a 4 K warm-up, random approach directions,
payloads 0..1 of 200 kg), then times the chunked GLS: plain (calib.estimation.gls_large)
and with thermal, backlash and compliance (calib.estimation.terms_large). Prints the
times, the peak memory and their ratios (target: time within 1.5x, memory independent of
the number of poses apart from the data).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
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
n, path = int(sys.argv[1]), sys.argv[2]
rng = np.random.default_rng(0)
nominal = default_design()
truth = perturbed(nominal, 48, rng)
p, R = poses(nominal, n, rng)
noise = PoseNoise(1e-5, 5e-5, 1e-6)
terms = planted(nominal, rng) if path == "terms" else {}
m = noisy(term_campaign(truth, terms, p, R, covariates(n, rng)), noise, rng)
del p, R
data_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
if path == "terms":
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    r = identify_gls_terms_large(nominal, m, 48, noise, tm)
else:
    r = identify_gls(nominal, m, 48, noise, chunk=4096)
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"time": dt, "peak_mb": peak, "data_mb": data_rss, "iterations": r.iterations}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100000)
    n = parser.parse_args().poses
    out = {}
    for path in ("plain", "terms"):
        run = subprocess.run(
            [sys.executable, "-c", CHILD, str(n), path, str(ROOT)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        out[path] = json.loads(run.stdout.strip().splitlines()[-1])
        o = out[path]
        print(
            f"{path:>6}: {n} poses, {o['time']:.2f} s ({o['iterations']} iterations), "
            f"peak {o['peak_mb']:.0f} MB (data {o['data_mb']:.0f} MB)"
        )
    ratio = out["terms"]["time"] / out["plain"]["time"]
    extra = (out["terms"]["peak_mb"] - out["terms"]["data_mb"]) / max(
        out["plain"]["peak_mb"] - out["plain"]["data_mb"], 1.0
    )
    print(f"time ratio terms/plain: {ratio:.2f} (target <= 1.5)")
    print(f"working-memory ratio terms/plain (peak less data): {extra:.2f}")


if __name__ == "__main__":
    main()
