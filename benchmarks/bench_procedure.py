"""The whole identification procedure beside its fit alone, on the same data, same run.

    python benchmarks/bench_procedure.py [--poses 200] [--targets 3] [--repeat 5] [--seed 0]

Ours: what `calib identify` does (calib.estimation.point_procedure.identify_point_measurements
for point data, calib.estimation.procedure.identify_measurements for pose data: guards,
the fit, the adequacy and trend tests, the unmodelled-term tests). The baseline: the
fit alone on the same data (calib.estimation.point_procedure.identify_points,
calib.estimation.gls.identify_gls). The ratio is what the procedure's checks cost on
top of the estimate. BLAS is pinned to one thread as in calib's entry points.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.estimation.gls import identify_gls
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.point_procedure import identify_point_measurements, identify_points
from calib.estimation.procedure import identify_measurements
from calib.mechanism.design import default_design
from calib.mechanism.frames import platform_in_tracker
from calib.mechanism.ik import leg_lengths
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, PointNoise
from calib.observations.poses import Measurements
from calib.threads import pin_blas_threads
from tests.point_data import targets_for
from tests.tracker_data import perturbed, poses, random_frames


def _median(f: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--targets", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    p, R = poses(nominal, args.poses, rng)
    q = (leg_lengths(truth, p, R) - truth.leg_offsets) / truth.leg_scales
    c = targets_for(nominal, args.targets, rng)
    frames = random_frames(nominal, rng)
    tb = frames.base_in_tracker
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    pn = PointNoise(10e-6, 0.0, 1e-6)
    points = PointMeasurements(y + rng.normal(0.0, 10e-6, y.shape), q, {})
    pc = NoiseChoice(pn, "noise given", kind="given")
    rows = [
        ("points, procedure / fit", lambda: identify_point_measurements(
            nominal, c, points, 48, "gls", pc, "p.csv", "tracker"
        ), lambda: identify_points(nominal, c, points, 48, pn, "tracker")),
    ]  # fmt: skip
    noise = PoseNoise(1e-5, 5e-5, 1e-6)
    pt, Rt = platform_in_tracker(frames, p, R)
    pt = pt + rng.normal(0.0, 1e-5, pt.shape)
    m = Measurements(pt, matrix_to_quat(Rt), q, {})
    choice = NoiseChoice(noise, "noise given", kind="given")
    rows.append(("poses, procedure / fit", lambda: identify_measurements(
        nominal, m, 48, "gls", choice, "m.csv", "tracker"
    ), lambda: identify_gls(nominal, m, 48, noise, frame="tracker")))  # fmt: skip
    print(f"{args.poses} poses, {args.targets} targets, model 48, tracker frame")
    for name, ours, base in rows:
        a, b = _median(ours, args.repeat), _median(base, args.repeat)
        print(f"{name:28s} {a * 1e3:9.1f} ms  {b * 1e3:9.1f} ms  ratio {a / b:6.2f}")


if __name__ == "__main__":
    pin_blas_threads()
    main()
