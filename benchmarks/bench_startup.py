"""Start-up: `python -m calib identify` on 50 poses beside `import numpy, scipy.linalg`.

    python benchmarks/bench_startup.py [--repeat 7]

Both are whole processes timed in the same run (best of `repeat`, the machine is
shared); target: the identification at most 2x the bare imports. Runs in the
default environment: calib pins its BLAS pools itself (calib.threads).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.files.design_json import write_design  # noqa: E402
from calib.mechanism.design import default_design  # noqa: E402
from calib.mechanism.fk import home_pose  # noqa: E402
from calib.mechanism.ik import inverse_kinematics  # noqa: E402
from calib.mechanism.rotations import rotvec_to_matrix  # noqa: E402
from calib.observations.noise import PoseNoise, sample_measurements  # noqa: E402
from calib.observations.poses import write_csv  # noqa: E402


def best_wall(cmd: list[str], repeat: int) -> float:
    """Best wall time of `repeat` runs of cmd [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (50, 3))
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (50, 3))) @ R0
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), PoseNoise(1e-5, 5e-5), rng)
    with tempfile.TemporaryDirectory() as tmp:
        write_design(nominal, Path(tmp) / "n.json")
        write_csv(m, Path(tmp) / "m.csv")
        ident = [sys.executable, "-m", "calib", "identify", "--nominal", f"{tmp}/n.json",
                 "--measurements", f"{tmp}/m.csv", "--out", f"{tmp}/r.json"]  # fmt: skip
        imports = [sys.executable, "-c", "import numpy, scipy.linalg"]
        base = best_wall(imports, args.repeat)
        ours = best_wall(ident, args.repeat)
    print(f"{'import numpy, scipy.linalg':<34} {base * 1e3:8.1f} ms")
    print(f"{'python -m calib identify (50)':<34} {ours * 1e3:8.1f} ms")
    verdict = "met" if ours <= 2 * base else "NOT met"
    print(f"{'ratio':<34} {ours / base:8.2f}x   target <= 2x: {verdict}")


if __name__ == "__main__":
    main()
