"""GLS from 1e3 to 1e6 poses: time and peak memory, chunked normal equations beside the
dense path in the same run.

    python benchmarks/bench_gls_scale.py [--sizes 1000,10000,100000,1000000] [--dense-max 100000]

Each (size, path) runs in its own process (peak RSS is per process): it simulates the
poses (base frame, model 36, 10 um / 50 urad / 1 um noise), then times identify_gls.
The dense path (calib.estimation.gls, the stacked whitened Jacobian's refined normal
equations, calib.estimation.least_squares) is the baseline; the
chunked one (calib.estimation.gls_large) is what identify_gls uses from 2000 poses on. Targets:
1e5 poses in <= 3 s and <= 0.5 GB peak; 1e6 must run.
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
from calib.mechanism.fk import home_pose
from calib.mechanism.design import default_design
from calib.estimation.gls import identify_gls
from calib.mechanism.ik import inverse_kinematics
from calib.observations.noise import PoseNoise, sample_measurements
from calib.mechanism.rotations import rotvec_to_matrix
n, path = int(sys.argv[1]), sys.argv[2]
rng = np.random.default_rng(0)
nominal = default_design()
truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
p0, R0 = home_pose(nominal)
p = p0 + rng.uniform(-0.03, 0.03, (n, 3))
R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (n, 3))) @ R0
noise = PoseNoise(1e-5, 5e-5, 1e-6)
m = sample_measurements(p, R, inverse_kinematics(truth, p, R), noise, rng)
del p, R
data_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
r = identify_gls(nominal, m, 36, noise, chunk=4096 if path == "chunked" else 0)
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"time": dt, "peak_mb": peak, "data_mb": data_rss, "iterations": r.iterations,
                  "theta0": float(r.theta[0])}))
"""


def run(n: int, path: str) -> dict[str, float] | None:
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), path, str(ROOT)], capture_output=True, text=True
    )
    if proc.returncode != 0:
        return None
    out: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000,100000,1000000")
    parser.add_argument("--dense-max", type=int, default=100000)
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(f"{'poses':>9} {'path':>8} {'time [s]':>10} {'us/pose':>9} {'peak [MB]':>10} "
          f"{'data [MB]':>10}  ratio (dense / chunked time)")  # fmt: skip
    for n in sizes:
        rows = {}
        for path in ("dense", "chunked"):
            if path == "dense" and n > args.dense_max:
                continue
            rows[path] = run(n, path)
        for path, r in rows.items():
            if r is None:
                print(f"{n:>9} {path:>8} failed")
                continue
            ratio = ""
            if path == "chunked" and rows.get("dense"):
                ratio = f"{rows['dense']['time'] / r['time']:.2f}x"  # type: ignore[index]
            print(f"{n:>9} {path:>8} {r['time']:10.3f} {r['time'] / n * 1e6:9.1f} "
                  f"{r['peak_mb']:10.0f} {r['data_mb']:10.0f}  {ratio}")  # fmt: skip


if __name__ == "__main__":
    main()
