"""Speed of the chain kinds against the UPS path, measured in the same run.

    python benchmarks/bench_chains.py [--poses N] [--settle M] [--repeat K] [--seed S]

Per kind (UPS through its ChainSet, PUS, RSS) on N poses around home: the residuals, the
pose and parameter Jacobians and the IK (what identification evaluates per iteration),
and the generic batched forward kinematics; the baseline is the UPS path of
calib.mechanism.ik and calib.mechanism.fk (the tuned batched Newton) on the same poses.
Then the bench: M poses settled noise-free by bench.sim.session.Session (UPS) and
bench.sim.chain_session.ChainSession (PUS, RSS), poses per second. Every time is the best
of K repeats (the machine is shared; the least disturbed repeat is the fastest). The
issue's bar: each kind within 2x of UPS.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common.threads import pin_threads
from bench.sim.chain_real import ChainPlatform
from bench.sim.chain_session import ChainSession
from bench.sim.real import HiddenErrors, RealPlatform
from bench.sim.session import Session
from calib.mechanism import fk, ik
from calib.mechanism.chains.fk import forward_kinematics, home_pose
from calib.mechanism.chains.interface import ChainSet, dense_jacobian
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix

Array = np.ndarray


def best(repeat: int, work: Callable[[], object]) -> float:
    """The fastest of `repeat` runs [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        work()
        times.append(time.perf_counter() - t0)
    return min(times)


def poses(chains: ChainSet, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """n poses around home: +-2 cm, +-0.05 rad (inside every kind's stroke)."""
    p0, R0 = home_pose(chains)
    p = p0 + rng.uniform(-0.02, 0.02, (n, 3))
    return p, rotvec_to_matrix(rng.uniform(-0.05, 0.05, (n, 3))) @ R0


def kinematics(chains: ChainSet, p: Array, R: Array) -> None:
    q = chains.inverse_kinematics(p, R)
    chains.residuals(p, R, q)
    chains.pose_jacobian(p, R, q)
    dense_jacobian(chains, p, R, q)


def main() -> None:
    pin_threads()
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--poses", type=int, default=10000)
    parser.add_argument("--settle", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    design = default_design()
    kinds: dict[str, ChainSet] = {
        "UPS": UpsChains(design, 42),
        "PUS": PusChains(default_pus_design(), 54),
        "RSS": RssChains(rss_design()),
    }
    rng = np.random.default_rng(args.seed)
    p, R = poses(kinds["UPS"], args.poses, rng)
    q = ik.inverse_kinematics(design, p, R)

    def ups_path() -> None:
        ik.residuals(design, p, R, q)
        ik.inverse_jacobian(design, p, R)
        ik.residual_jacobian(design, p, R, 42, q)

    base_kin = best(args.repeat, ups_path)
    base_fk = best(args.repeat, lambda: fk.forward_kinematics(design, q))
    print(f"{args.poses} poses; baseline UPS ik {base_kin * 1e3:.1f} ms, fk {base_fk * 1e3:.1f} ms")
    print("kind  kinematics [ms]  / ik   FK [ms]  / fk")
    for name, chains in kinds.items():
        pk, Rk = poses(chains, args.poses, np.random.default_rng(args.seed))
        qk = chains.inverse_kinematics(pk, Rk)
        t_kin = best(args.repeat, partial(kinematics, chains, pk, Rk))
        t_fk = best(args.repeat, partial(forward_kinematics, chains, qk))
        print(
            f"{name}   {t_kin * 1e3:10.1f}  {t_kin / base_kin:6.2f}  {t_fk * 1e3:8.1f}  "
            f"{t_fk / base_fk:5.2f}"
        )
    m = args.settle
    ups = Session(RealPlatform.from_seed(design, args.seed, HiddenErrors()))
    pu, Ru = poses(kinds["UPS"], m, np.random.default_rng(args.seed))
    cmd = ups.nominal_commands(pu, matrix_to_quat(Ru))
    base_settle = best(args.repeat, lambda: ups.settle(cmd, keep_states=False))
    print(f"settle {m} poses: UPS {m / base_settle:.0f} poses/s")
    for name in ("PUS", "RSS"):
        nominal = kinds[name]
        assert isinstance(nominal, PusChains | RssChains)
        session = ChainSession(ChainPlatform.from_seed(nominal, args.seed))
        pc, Rc = poses(nominal, m, np.random.default_rng(args.seed))
        c = session.nominal_commands(pc, matrix_to_quat(Rc))
        t = best(args.repeat, partial(session.settle, c, keep_states=False))
        print(f"settle {m} poses: {name} {m / t:.0f} poses/s, {t / base_settle:.2f} x UPS time")


if __name__ == "__main__":
    main()
