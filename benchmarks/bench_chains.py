"""Speed of the chain kinds against the UPS path, measured in the same run.

    python benchmarks/bench_chains.py [--poses N] [--settle M] [--repeat K] [--seed S]

Per kind (UPS through its ChainSet, PUS, RSS) on N poses around home: the residuals, the
pose and parameter Jacobians and the IK (what identification evaluates per iteration),
and the generic batched forward kinematics; the baseline is the UPS path of
calib.mechanism.ik and calib.mechanism.fk (the tuned batched Newton) on the same poses.
Then the bench: M poses settled noise-free by bench.sim.session.Session (UPS) and
bench.sim.chain_session.ChainSession (PUS, RSS), poses per second. Every time is the best
of K rounds, each round running every entry in turn (the machine is shared; the least
disturbed repeat is the fastest). The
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


def interleaved(
    repeat: int,
    work: dict[str, Callable[[], object]],
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """The fastest of `repeat` rounds [s] of each entry, the entries run in turn each round
    (a load on the shared machine then weighs on all of them alike); `clock` the timer
    (time.process_time: this process's CPU time, steadier on a loaded machine)."""
    times: dict[str, list[float]] = {name: [] for name in work}
    for _ in range(repeat):
        for name, run in work.items():
            t0 = clock()
            run()
            times[name].append(clock() - t0)
    return {name: min(values) for name, values in times.items()}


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

    work: dict[str, Callable[[], object]] = {
        "ik": ups_path,
        "fk": partial(fk.forward_kinematics, design, q),
    }
    for name, chains in kinds.items():
        pk, Rk = poses(chains, args.poses, np.random.default_rng(args.seed))
        work[f"{name} kinematics"] = partial(kinematics, chains, pk, Rk)
        work[f"{name} FK"] = partial(forward_kinematics, chains, chains.inverse_kinematics(pk, Rk))
    t = interleaved(args.repeat, work)
    print(f"{args.poses} poses; baseline UPS ik {t['ik'] * 1e3:.1f} ms, fk {t['fk'] * 1e3:.1f} ms")
    print("kind  kinematics [ms]  / ik   FK [ms]  / fk")
    for name in kinds:
        t_kin, t_fk = t[f"{name} kinematics"], t[f"{name} FK"]
        print(
            f"{name}   {t_kin * 1e3:10.1f}  {t_kin / t['ik']:6.2f}  {t_fk * 1e3:8.1f}  "
            f"{t_fk / t['fk']:5.2f}"
        )
    m = args.settle
    ups = Session(RealPlatform.from_seed(design, args.seed, HiddenErrors()))
    pu, Ru = poses(kinds["UPS"], m, np.random.default_rng(args.seed))
    settles: dict[str, Callable[[], object]] = {
        "UPS": partial(ups.settle, ups.nominal_commands(pu, matrix_to_quat(Ru)), keep_states=False)
    }
    for name in ("PUS", "RSS"):
        nominal = kinds[name]
        assert isinstance(nominal, PusChains | RssChains)
        session = ChainSession(ChainPlatform.from_seed(nominal, args.seed))
        pc, Rc = poses(nominal, m, np.random.default_rng(args.seed))
        c = session.nominal_commands(pc, matrix_to_quat(Rc))
        settles[name] = partial(session.settle, c, keep_states=False)
    t = interleaved(args.repeat, settles)
    for name, seconds in t.items():
        print(
            f"settle {m} poses: {name} {m / seconds:.0f} poses/s, "
            f"{seconds / t['UPS']:.2f} x UPS time"
        )


if __name__ == "__main__":
    main()
