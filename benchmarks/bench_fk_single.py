"""Single-pose forward kinematics (a controller's tick) beside numpy baselines, same run.

    python benchmarks/bench_fk_single.py [--ticks 2000] [--repeat 7]

A smooth 1 kHz-like trajectory; each tick solves one pose from the encoder readings.
Ours: calib.mechanism.fk_single.SinglePoseFK (warm start, extrapolated, numba-compiled kernel
calib.mechanism.fk_kernel). Baselines: the same warm-started algorithm written with numpy 6x6
operations (the previous calib.mechanism.fk_single), and the batched
calib.mechanism.fk.forward_kinematics
called with one pose per tick (home start each call). Times are medians of `repeat`
passes over the trajectory (the machine is shared). Target: <= 50 us per call.

The floating-point work of one tick is about 2.8 kflop (a Newton step: legs 6x(9+9),
J_x 6x(3+9), a 6x6 inverse ~ 400, steps, the condition check). Also printed: what numba
costs a process (import, compiling with an empty cache, loading from the cache), each in
a fresh interpreter, and the largest difference from the batched solver [m].
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calib.mechanism.design import Design, default_design  # noqa: E402
from calib.mechanism.fk import SINGULAR_CONDITION, forward_kinematics, home_pose  # noqa: E402
from calib.mechanism.fk_single import SinglePoseFK  # noqa: E402
from calib.mechanism.ik import inverse_kinematics  # noqa: E402
from calib.mechanism.rotations import rotvec_to_matrix  # noqa: E402
from calib.threads import pin_blas_threads  # noqa: E402

Array = NDArray[np.float64]


class NumpySinglePose:
    """The baseline: the same warm start, Newton and chord steps in numpy 6x6 operations."""

    def __init__(self, design: Design) -> None:
        self.p, self.R = home_pose(design)
        self.a, self.b = np.array(design.platform_joints), np.array(design.base_joints)
        self.L0, self.s = np.array(design.leg_offsets), np.array(design.leg_scales)
        a = self.a
        self.scale = float(np.sqrt(np.mean(np.sum((a - a.mean(axis=0)) ** 2, axis=1))))
        self.velocity: tuple[Array, Array] | None = None

    def reset(self, p0: Array, R0: Array) -> None:
        self.p, self.R, self.velocity = p0.copy(), R0.copy(), None

    def legs(self, p: Array, R: Array, target: Array) -> tuple[Array, Array, Array, Array]:
        Ra = self.a @ R.T
        legs = Ra + (p - self.b)
        lengths = np.sqrt(np.einsum("ij,ij->i", legs, legs))
        return Ra, legs, lengths, target - lengths

    def solve(self, q: Array) -> tuple[Array, Array]:
        target = self.L0 + self.s * q
        p, R = self.p, self.R
        if self.velocity is not None:
            p, R = p + self.velocity[0], self.velocity[1] @ R
        Ra, legs, lengths, err = self.legs(p, R, target)
        err_max, X, J = float(np.abs(err).max()), None, None
        for _ in range(30):
            if err_max <= 1e-13:
                break
            if X is None:
                u = legs / lengths[:, None]
                J = np.concatenate([u, np.cross(Ra, u)], axis=1)
                X = np.linalg.inv(J)
            step = X @ err
            w = step[3:]
            t = float(np.sqrt(w @ w))
            K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
            sa, sb = (1.0, 0.5) if t < 1e-8 else (np.sin(t) / t, (1 - np.cos(t)) / t**2)
            p, R = p + step[:3], (np.eye(3) + sa * K + sb * (K @ K)) @ R
            Ra, legs, lengths, err = self.legs(p, R, target)
            new_max = float(np.abs(err).max())
            if new_max > max(1e-2 * err_max, 1e-13):
                X = None
            err_max = new_max
        if J is None or X is None:
            u = legs / lengths[:, None]
            J = np.concatenate([u, np.cross(Ra, u)], axis=1)
            X = np.linalg.inv(J)
        Js, Xs = J.copy(), X.copy()
        Js[:, 3:] /= self.scale
        Xs[3:] *= self.scale
        cond = float(np.abs(Js).sum(axis=0).max() * np.abs(Xs).sum(axis=0).max())
        if not cond <= SINGULAR_CONDITION:
            raise RuntimeError("singular")
        R = 1.5 * R - 0.5 * (R @ R.T @ R)
        dp, dR = p - self.p, R @ self.R.T
        self.velocity = (dp, dR) if float(dp @ dp) < 1e-4 and np.trace(dR) >= 3 - 1e-4 else None
        self.p, self.R = p, R
        return p, R


def median_per_call(fk: SinglePoseFK | NumpySinglePose, q: Array, p0: Array, R0: Array,
                    repeat: int) -> float:  # fmt: skip
    """Median over `repeat` passes of the mean time per call [s]."""
    times = []
    for _ in range(repeat):
        fk.reset(p0, R0)
        t0 = time.perf_counter()
        for qi in q:
            fk.solve(qi)
        times.append((time.perf_counter() - t0) / len(q))
    return float(np.median(times))


def fresh_process(code: str, env: dict[str, str]) -> float:
    """Wall time [s] that `code` reports (a float on stdout) in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, env={**os.environ, **env}, check=True)  # fmt: skip
    return float(out.stdout.strip().splitlines()[-1])


TIMED = "import time; t0 = time.perf_counter(); {}; print(time.perf_counter() - t0)"
FIRST_TICK = (
    "from calib.mechanism.fk_single import SinglePoseFK;"
    " from calib.mechanism.design import default_design;"
    " SinglePoseFK(default_design())"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    pin_blas_threads()
    design = default_design()
    p0, R0 = home_pose(design)
    t = np.linspace(0.0, 2.0, args.ticks)  # 2 s of motion at ticks / 2 Hz sampling
    w = 2 * np.pi * 0.5
    p = p0 + 0.04 * np.stack([np.sin(w * t), np.cos(w * t) - 1, 0.5 * np.sin(2 * w * t)], 1)
    R = rotvec_to_matrix(0.1 * np.stack([np.sin(w * t), np.sin(1.5 * w * t), 1 - np.cos(w * t)], 1))
    q = inverse_kinematics(design, p, R @ R0)
    fk = SinglePoseFK(design)
    ours = median_per_call(fk, q, p0, R0, args.repeat)
    numpy_warm = median_per_call(NumpySinglePose(design), q, p0, R0, max(1, args.repeat // 2))
    n_base = min(200, len(q))
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        for qi in q[:n_base]:
            forward_kinematics(design, qi[None])
        times.append((time.perf_counter() - t0) / n_base)
    batched_one = float(np.median(times))
    fk.reset(p0, R0)
    single = np.array([fk.solve(qi)[0] for qi in q])
    batched = forward_kinematics(design, q)
    diff = float(np.abs(single - batched.positions).max())
    with tempfile.TemporaryDirectory() as cache:
        empty = {"NUMBA_CACHE_DIR": cache}
        import_numba = min(fresh_process(TIMED.format("import numba"), {}) for _ in range(3))
        cold = fresh_process(TIMED.format(FIRST_TICK), empty)
        cached = min(fresh_process(TIMED.format(FIRST_TICK), empty) for _ in range(3))
    # [s] at 1 Gflop/s, a conservative scalar rate (AVX-512 FMA: up to 32 flop per cycle):
    # a tick is bound by call overhead and dependent 6x6 arithmetic, not by flops.
    flop_limit = 2.8e3 / 1e9
    print(f"single-pose FK, {args.ticks} ticks, median of {args.repeat} passes")

    def line(name: str, value: float, extra: str = "") -> None:
        print(f"{name:<44} {value * 1e6:10.1f} us/call {extra}")

    line("ours: numba kernel, warm start", ours, f"  = {2.8e3 / ours / 1e9:.2f} Gflop/s effective")
    line(
        "baseline: numpy warm start (same algorithm)",
        numpy_warm,
        f"  ratio {numpy_warm / ours:.1f}x",
    )
    line(
        "baseline: batched FK, one pose per call", batched_one, f"  ratio {batched_one / ours:.1f}x"
    )
    line("2.8 kflop at 1 Gflop/s (conservative scalar)", flop_limit)
    print(f"{'max |p_single - p_batched|':<44} {diff:10.2e} m (test bar 1e-13 m)")
    print(f"{'process: import numba':<44} {import_numba:10.3f} s")
    print(f"{'process: constructor, empty numba cache':<44} {cold:10.3f} s (compiles the kernel)")
    print(f"{'process: constructor, numba cache filled':<44} {cached:10.3f} s (loads it)")
    print(f"target <= 50 us/call: {'met' if ours <= 50e-6 else 'NOT met'}")


if __name__ == "__main__":
    main()
