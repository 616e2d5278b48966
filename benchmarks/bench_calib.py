"""Speed of the calib core beside scipy on the same problems, measured in the same run.

    python benchmarks/bench_calib.py [--poses 10000] [--id-poses 50] [--repeat 5] [--seed 0]

Figures, not tests: each line gives our time, the baseline's (scipy, or for forward
kinematics a plain batched numpy Newton), their ratio, and the target where there
is one. Times are medians of repeated calls (the machine is shared). Run from the
repository root. On a loaded machine,
multi-threaded OpenBLAS makes small LAPACK calls (the (600, 36) QR of identification)
erratic, up to 10x slower: the script pins BLAS to one thread as calib's entry points do
(calib.threads; the usual environment variables override), for both sides.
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

from calib.estimation.gls import identify_gls, whitened_problem
from calib.estimation.paper import identify_paper
from calib.mechanism.design import Design, default_design
from calib.mechanism.fk import forward_kinematics, home_pose
from calib.mechanism.ik import (
    inverse_jacobian,
    inverse_kinematics,
    leg_lengths,
    residual_jacobian,
    residual_jacobian_blocks,
    residuals,
)
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.threads import pin_blas_threads, user_set_threads
from tests.previous_paper import previous_paper

Array = NDArray[np.float64]


def best_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of `repeat` calls [s] (the median resists the other users' load)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def paired_times(
    ours: Callable[[], object], base: Callable[[], object], repeat: int
) -> tuple[float, float]:
    """Median wall times [s] of `repeat` calls each, alternating, so both see the same load."""
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeat):
        for fn, out in ((ours, times[0]), (base, times[1])):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
    return float(np.median(times[0])), float(np.median(times[1]))


def poses(design: Design, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    p0, R0 = home_pose(design)
    p = p0 + rng.uniform(-0.03, 0.03, (n, 3))
    return p, rotvec_to_matrix(rng.uniform(-0.1, 0.1, (n, 3))) @ R0


def row(name: str, ours: float, base: float, base_label: str, target: str, met: str) -> None:
    print(
        f"{name:<34} {ours * 1e3:>10.3f} ms {base * 1e3:>12.3f} ms {base / ours:>8.1f}x"
        f"  {target:<22} {met:<4} baseline: {base_label}"
    )


def bench_ik_jacobian(design: Design, n: int, repeat: int, rng: np.random.Generator) -> None:
    p, R = poses(design, n, rng)
    q = inverse_kinematics(design, p, R)
    theta0 = design.to_theta(36)

    def ours() -> None:
        residuals(design, p, R, q)
        residual_jacobian_blocks(design, p, R, 36)

    def fun(theta: Array) -> Array:
        return residuals(design.with_theta(theta), p, R, q).ravel()

    # scipy's own route to the same pair: one least_squares evaluation with its 2-point
    # finite-difference Jacobian (37 batched residual calls), stopped after that evaluation.
    def scipy() -> None:
        least_squares(fun, theta0, jac="2-point", method="trf", max_nfev=1)

    row(
        f"IK + residual Jacobian, {n} poses",
        best_time(ours, repeat),
        best_time(scipy, max(1, repeat // 2)),
        "least_squares 2-point jac, 1 evaluation",
        "-",
        "",
    )
    ours_dense = best_time(lambda: residual_jacobian(design, p, R, 36), repeat)
    print(f"{'  (dense (n, 6, 36) Jacobian)':<34} {ours_dense * 1e3:>10.3f} ms")


def plain_newton_fk(design: Design, q: Array, tol: float = 1e-13) -> tuple[Array, Array]:
    """The baseline: batched Newton from home, one np.linalg.solve of (n, 6, 6) per step.

    Every pose is stepped until the worst leg error is below tol (no active set, no chord
    steps, no condition check): what a numpy user writes first.
    """
    p_home, R_home = home_pose(design)
    target = design.leg_offsets + design.leg_scales * q
    p = np.repeat(p_home[None], len(q), axis=0)
    R = np.repeat(R_home[None], len(q), axis=0)
    for _ in range(30):
        err = target - leg_lengths(design, p, R)
        if np.max(np.abs(err)) <= tol:
            break
        step = np.linalg.solve(inverse_jacobian(design, p, R), err[..., None])[..., 0]
        p, R = p + step[:, :3], rotvec_to_matrix(step[:, 3:]) @ R
    return p, R


def bench_fk(design: Design, n: int, repeat: int, rng: np.random.Generator) -> None:
    p, R = poses(design, n, rng)
    q = inverse_kinematics(design, p, R)
    ours, base = paired_times(
        lambda: forward_kinematics(design, q).raise_on_failure(),
        lambda: plain_newton_fk(design, q),
        2 * repeat + 1,
    )
    ours_p = forward_kinematics(design, q).positions
    diff = float(np.abs(ours_p - plain_newton_fk(design, q)[0]).max())
    rate = n / ours
    row(
        f"FK (Newton), {n} poses",
        ours,
        base,
        f"plain batched numpy Newton (|dp| {diff:.1e} m)",
        ">= 3e5 poses/s",
        "yes" if rate >= 3e5 else "NO",
    )
    # About 2.8 kflop per pose (four Newton steps of legs, J_x, a 6x6 solve, the update,
    # and the condition check): the rate as effective flop/s, against 1 Gflop/s (a
    # conservative scalar rate); a core's AVX-512 FMA peak is up to 32 flop per cycle.
    gflops = rate * 2.8e3 / 1e9
    print(f"{'  (our rate)':<34} {rate:>10.3g} poses/s = {gflops:.2f} Gflop/s at 2.8 kflop/pose")
    print(f"{'  (at 1 Gflop/s)':<34} {1e9 / 2.8e3:>10.3g} poses/s")


def scipy_lm(fun: Callable[[Array], Array], jac: Callable[[Array], Array], x0: Array) -> Array:
    """scipy's Levenberg-Marquardt to round-off (tolerances 1e-15): the baseline solver."""
    sol = least_squares(fun, x0, jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    out: Array = sol.x
    return out


def bench_identify(design: Design, n: int, repeat: int, rng: np.random.Generator) -> None:
    truth = design.with_theta(design.to_theta(36) + rng.normal(0, 3e-4, 36))
    p, R = poses(design, n, rng)
    # The bench's default tracker noise (noise-free data would take one step fewer).
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), PoseNoise(10e-6, 50e-6), rng)
    Rm = m.rotations
    result = identify_paper(design, m, 36)

    def fun(theta: Array) -> Array:
        return residuals(design.with_theta(theta), m.positions, Rm, m.encoders).ravel()

    def jac(theta: Array) -> Array:
        J = residual_jacobian(design.with_theta(theta), m.positions, Rm, 36)
        return J.reshape(-1, 36)

    def scipy() -> Array:
        return scipy_lm(fun, jac, design.to_theta(36))

    ours, base = paired_times(lambda: identify_paper(design, m, 36), scipy, repeat * 10)
    # The previous implementation's iteration alone (per-chain QR steps, no checks, no
    # result), kept by the equivalence test: what the fixed costs weigh beside it.
    pos, enc = m.positions, m.encoders
    _, before = paired_times(
        lambda: identify_paper(design, m, 36),
        lambda: previous_paper(design, pos, Rm, enc, 36),
        repeat * 10,
    )
    diff = np.abs(scipy() - result.theta).max()
    row(
        f"paper method 36 params, {n} poses",
        ours,
        base,
        f"stacked least_squares lm, analytic jac (|dtheta| {diff:.1e} m)",
        "<= 1 ms (50 poses)",
        "yes" if ours <= 1e-3 else "NO",
    )
    label = "  (previous QR iteration only)"
    print(f"{label:<34} {before * 1e3:>10.3f} ms  ratio {before / ours:.1f}x")


def bench_gls(design: Design, n: int, repeat: int, rng: np.random.Generator) -> None:
    truth = design.with_theta(design.to_theta(36) + rng.normal(0, 3e-4, 36))
    p, R = poses(design, n, rng)
    noise = PoseNoise(10e-6, 50e-6, 0.0)  # the bench's default tracker
    m = sample_measurements(p, R, inverse_kinematics(truth, p, R), noise, rng)
    result = identify_gls(design, m, 36, noise)
    ours = best_time(lambda: identify_gls(design, m, 36, noise), repeat * 10)

    # The same whitened problem: residuals whitened by C_j evaluated at the current theta,
    # Jacobian L^-1 J_theta (the weights' own derivative left out, as in ours).
    def fun(theta: Array) -> Array:
        return whitened_problem(design.with_theta(theta), m, noise, 36)[1].ravel()

    def jac(theta: Array) -> Array:
        return whitened_problem(design.with_theta(theta), m, noise, 36)[2].reshape(-1, 36)

    def scipy() -> Array:
        return scipy_lm(fun, jac, design.to_theta(36))

    base = best_time(scipy, repeat * 2)
    diff = np.abs(scipy() - result.theta).max()
    std = float(np.min(result.parameter_std))
    row(
        f"GLS 36 params, {n} poses",
        ours,
        base,
        f"least_squares lm, same whitened problem (|dtheta| {diff:.1e} m,"
        f" {diff / std:.1e} of the smallest std)",
        "-",
        "",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=10_000, help="poses for IK and FK")
    parser.add_argument("--id-poses", type=int, default=50, help="poses for identification")
    parser.add_argument("--repeat", type=int, default=5, help="timed repetitions (median kept)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    design = default_design()
    pin_blas_threads()
    blas = "set by the environment" if user_set_threads() else "1 (calib.threads)"
    print(f"calib benchmarks (seed {args.seed}, BLAS threads {blas});")
    print("ratio = baseline time / our time")
    print(f"{'problem':<34} {'ours':>13} {'baseline':>15} {'ratio':>9}  {'target':<22} met")
    bench_ik_jacobian(design, args.poses, args.repeat, rng)
    bench_fk(design, args.poses, args.repeat, rng)
    bench_identify(design, args.id_poses, args.repeat, rng)
    bench_gls(design, args.id_poses, args.repeat, rng)
    return 0


if __name__ == "__main__":
    sys.exit(main())
