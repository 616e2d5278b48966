"""`python -m calib identify` from 50 to 1e6 poses: wall time and peak memory of the
whole command beside reading the same CSV with numpy alone, in the same run.

    python benchmarks/bench_identify_scale.py [--sizes 50,100000,1000000] [--repeat 3]

Each size gets a CSV of simulated poses (base frame, model 36, 10 um / 50 urad / 1 um
noise in the sidecar) in a temporary folder. Two commands are timed as whole processes
(best of `repeat`; peak RSS of that process from `os.wait4`): the baseline
`python -c "import numpy; numpy.loadtxt(CSV)"`, the least any tool reading the file
pays, and the identification. Targets: at 50 poses the start-up bar of
benchmarks/bench_startup.py; 1e5 poses in a few seconds under 0.5 GB; 1e6 must run.
Runs in the default environment: calib pins its BLAS pools itself (calib.threads).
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.files.design_json import write_design  # noqa: E402
from calib.mechanism.design import default_design  # noqa: E402
from calib.mechanism.fk import home_pose  # noqa: E402
from calib.mechanism.ik import inverse_kinematics  # noqa: E402
from calib.mechanism.rotations import rotvec_to_matrix  # noqa: E402
from calib.observations.noise import PoseNoise, sample_measurements  # noqa: E402
from calib.observations.poses import COLUMNS, metadata_path  # noqa: E402

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def write_data(n: int, folder: Path) -> Path:
    """Nominal design and an `n`-pose CSV (17 significant digits) with its noise sidecar."""
    rng = np.random.default_rng(0)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0.0, 1e-3, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.03, 0.03, (n, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (n, 3))) @ R0
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), NOISE, rng)
    write_design(nominal, folder / "nominal.json")
    csv = folder / f"m{n}.csv"
    rows = np.concatenate([m.positions, m.quaternions, m.encoders], axis=1)
    np.savetxt(csv, rows, fmt="%.17g", delimiter=",", header=",".join(COLUMNS), comments="")
    sidecar = {"noise": {"sigma_position": NOISE.sigma_position,
                         "sigma_rotation": NOISE.sigma_rotation,
                         "sigma_encoder": NOISE.sigma_encoder}}  # fmt: skip
    metadata_path(csv).write_text(json.dumps(sidecar) + "\n")
    return csv


def measure(cmd: list[str], repeat: int) -> tuple[float, float]:
    """Best wall time [s] and the largest peak RSS [MB] of `repeat` runs of `cmd`."""
    best, peak = float("inf"), 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(proc.pid, 0)
        elapsed = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            assert proc.stderr is not None
            raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stderr.read().decode()}")
        best, peak = min(best, elapsed), max(peak, usage.ru_maxrss / 1024)
    return best, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="50,100000,1000000")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"{'poses':>8} {'command':<22} {'wall [s]':>9} {'peak [MB]':>10}  ratio to reading")
    for n in (int(s) for s in args.sizes.split(",")):
        with tempfile.TemporaryDirectory() as tmp:
            csv = write_data(n, Path(tmp))
            read = [sys.executable, "-c", f"import numpy; numpy.loadtxt({str(csv)!r}, "
                    "delimiter=',', skiprows=1)"]  # fmt: skip
            ident = [sys.executable, "-m", "calib", "identify", "--nominal",
                     f"{tmp}/nominal.json", "--measurements", str(csv), "--out",
                     f"{tmp}/r.json"]  # fmt: skip
            repeat = args.repeat if n <= 100000 else 1
            t_read, m_read = measure(read, repeat)
            t_ident, m_ident = measure(ident, repeat)
        print(f"{n:8d} {'numpy.loadtxt (base)':<22} {t_read:9.2f} {m_read:10.0f}")
        print(f"{n:8d} {'calib identify':<22} {t_ident:9.2f} {m_ident:10.0f}"
              f"  {t_ident / t_read:5.2f}x time, {m_ident / m_read:5.2f}x memory")  # fmt: skip


if __name__ == "__main__":
    main()
