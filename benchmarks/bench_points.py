"""Identification from point measurements beside scipy on the same problem, same run.

    python benchmarks/bench_points.py [--poses 100] [--targets 1] [--repeat 10] [--seed 0]

Ours: calib.estimation.point_procedure.identify_points (the one core's Gauss-Newton with step
control in the gauge subspace, calib.estimation.core). The
baseline: scipy.optimize.least_squares (Levenberg-Marquardt) on the same whitened
residuals and the same analytic Jacobian in the same gauge-fixed coordinates, from the
same start (calib.estimation.point_problem.PointObservations.start). Target: <= 20 ms for 100
poses, one target, model 36, on one core, and faster than the baseline. BLAS is pinned
to one thread as in calib's entry points (calib.threads; the environment overrides).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.estimation.point_forward import point_linearise
from calib.estimation.point_problem import gauge_basis, update_point_estimate
from calib.estimation.point_procedure import identify_points, point_observations
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.frames import Transform
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, PointNoise
from calib.threads import pin_blas_threads

Array = NDArray[np.float64]


def best_time(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of `repeat` calls [s] (best-of filters out the other users' load)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--targets", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    pin_blas_threads()
    rng = np.random.default_rng(args.seed)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0, 3e-4, 36))
    p0, R0 = home_pose(nominal)
    n, k = args.poses, args.targets
    p = p0 + rng.uniform(-0.03, 0.03, (n, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (n, 3))) @ R0
    c = rng.uniform(-0.2, 0.2, (k, 3))
    tb = Transform(np.array([2.0, 0.5, 1.0]), rotvec_to_matrix(np.array([0.3, -2.0, 0.4])))
    noise = PointNoise(10e-6, 0.0, 1e-6)
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    y = y + rng.normal(0.0, noise.sigma_point, y.shape)
    m = PointMeasurements(y, inverse_kinematics(truth, p, R))
    result = identify_points(nominal, c, m, 36, noise, "tracker")
    ours = best_time(lambda: identify_points(nominal, c, m, 36, noise, "tracker"), args.repeat)

    start = point_observations(nominal, c, m, 36, noise, "tracker", "bench").start()
    U = gauge_basis(nominal, 36, k, True)

    def at(z: Array) -> object:
        e = update_point_estimate(start, 36, U @ z)
        return point_linearise(e.design, e.targets, e.base_in_tracker, m, 36, noise)

    def fun(z: Array) -> Array:
        return at(z).whitened.reshape(-1)  # type: ignore[attr-defined, no-any-return]

    def jac(z: Array) -> Array:
        W = at(z).whitened_jacobian  # type: ignore[attr-defined]
        out: Array = W.reshape(-1, W.shape[-1]) @ U
        return out

    def scipy() -> Array:
        sol = least_squares(
            fun, np.zeros(U.shape[1]), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        out: Array = sol.x
        return out

    base = best_time(scipy, max(2, args.repeat // 3))
    z = scipy()
    # Both minimise the same whitened cost; ours also applies the exact Kabsch gauge at
    # the end, so the costs (not the coordinates) are compared.
    cost_scipy = float(np.sum(fun(z) ** 2))
    cost_result = float(result.adequacy.chi2) if result.adequacy else float("nan")
    print(f"point identification, {n} poses, {k} target(s), model 36")
    print(f"{'ours':>10} {ours * 1e3:9.3f} ms   ({result.iterations} iterations)")
    print(f"{'scipy lm':>10} {base * 1e3:9.3f} ms")
    print(f"{'ratio':>10} {base / ours:9.2f}x   target: <= 20 ms and > 1x: "
          f"{'met' if ours <= 0.020 and base > ours else 'NOT met'}")  # fmt: skip
    print(f"chi-square at the solution: ours {cost_result:.6g}, scipy {cost_scipy:.6g}")


if __name__ == "__main__":
    main()
