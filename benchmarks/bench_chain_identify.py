"""Speed of identification per chain kind against the UPS path, measured in the same run.

    python benchmarks/bench_chain_identify.py [--poses 100] [--repeat 7] [--seed 0] [--small]
        [--seeds K] [--cpu]

N noisy poses (10 um, 50 urad, encoders 1 um or 10 urad) of a machine with a hidden error
in every parameter, drawn as `bench measure` and `bench run` draw calibration poses
(bench.measure.campaign.sample_poses: +-10 % of the platform radius, +-0.1 rad), or with
--small in bench_chains' +-2 cm, +-0.05 rad box (there the RSS motor axes are weakly
determined, std up to 24 mrad, and Gauss-Newton takes 10 steps instead of 6); GLS
through the one core from the nominal. Baseline: UPS model 48
through calib.estimation.gls.identify_gls (the production path). Then UPS 48 through the
chain observation model (the generic ChainSet path), PUS 54 and 60, RSS 66, each with its
ratio to the baseline (the issue's bar: within 2x). Best of K interleaved rounds.
With --seeds K, K campaigns (seeds seed..seed+K-1) in turn, each kind's ratio and
Gauss-Newton iterations per campaign, then the median ratio: the iterations to reach the
round-off floor vary by a few from campaign to campaign (RSS 7-10, UPS 6), and with them
one campaign's ratio. --cpu times this process's CPU time instead of the wall clock.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.measure.campaign import sample_poses
from benchmarks.bench_chains import interleaved, poses
from calib.estimation.chain_model import ChainObservations
from calib.estimation.core import identify
from calib.estimation.gls import identify_gls
from calib.estimation.paper import SolverOptions
from calib.estimation.result import IdentificationResult
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.threads import pin_blas_threads


def campaign(
    nominal: ChainSet, n: int, seed: int, sigma_q: float, small: bool = False
) -> Measurements:
    """n noisy poses of `nominal` with a seeded 1 mm / 1 mrad error in every parameter."""
    rng = np.random.default_rng(seed)
    true = nominal.with_theta(nominal.to_theta() + rng.normal(0.0, 1e-3, nominal.model))
    p, R = poses(true, n, rng) if small else sample_poses(true, n, rng)
    q = true.inverse_kinematics(p, R)
    p_meas = p + rng.normal(0.0, 10e-6, p.shape)
    R_meas = rotvec_to_matrix(rng.normal(0.0, 50e-6, p.shape)) @ R
    return Measurements(p_meas, matrix_to_quat(R_meas), q + rng.normal(0.0, sigma_q, q.shape))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=1, help="campaigns, from --seed on")
    parser.add_argument("--small", action="store_true", help="bench_chains' small pose box")
    parser.add_argument("--cpu", action="store_true", help="CPU time, not wall time")
    args = parser.parse_args()
    pin_blas_threads()
    box = "+-2 cm, +-0.05 rad" if args.small else "bench measure's poses"
    clock = "CPU time" if args.cpu else "wall time"
    print(f"identification of {args.poses} poses ({box}), best of {args.repeat} rounds, {clock}")
    ratios: dict[str, list[float]] = {}
    for seed in range(args.seed, args.seed + args.seeds):
        times, iterations = measured(args, seed)
        base = times[BASELINE]
        if args.seeds > 1:
            print(f" seed {seed}")
        for name, t in times.items():
            ratios.setdefault(name, []).append(t / base)
            print(
                f"  {name:24s} {t * 1e3:8.2f} ms   ratio to UPS {t / base:5.2f}  (bar 2)"
                f"  {iterations[name]} iterations"
            )
    if args.seeds > 1:
        print(f"median ratio over {args.seeds} campaigns (min-max)")
        for name, values in ratios.items():
            print(f"  {name:24s} {np.median(values):5.2f}  ({min(values):.2f}-{max(values):.2f})")


BASELINE = "UPS 48 (identify_gls)"


def measured(args: argparse.Namespace, seed: int) -> tuple[dict[str, float], dict[str, int]]:
    """Best times [s] and Gauss-Newton iterations of every entry on campaign `seed`."""
    opts = SolverOptions()
    ups = default_design()
    kinds: dict[str, tuple[ChainSet, float]] = {
        "UPS 48 (chain model)": (UpsChains(ups, 48), 1e-6),
        "PUS 54": (PusChains(default_pus_design(), 54), 1e-6),
        "PUS 60": (PusChains(default_pus_design(), 60), 1e-6),
        "RSS 66": (RssChains(rss_design()), 10e-6),
    }
    m_ups = campaign(UpsChains(ups, 48), args.poses, seed, 1e-6, args.small)
    noise_ups = PoseNoise(10e-6, 50e-6, 1e-6)
    work: dict[str, Callable[[], IdentificationResult[Any]]] = {
        BASELINE: lambda: identify_gls(ups, m_ups, 48, noise_ups, opts)
    }
    for name, (chains, sigma_q) in kinds.items():
        m = (
            m_ups
            if chains.architecture == "UPS"
            else campaign(chains, args.poses, seed, sigma_q, args.small)
        )
        obs = ChainObservations(chains, m, PoseNoise(10e-6, 50e-6, sigma_q))
        work[name] = partial(identify, obs, opts)
    iterations = {name: run().iterations for name, run in work.items()}
    times = interleaved(
        args.repeat, dict(work), time.process_time if args.cpu else time.perf_counter
    )
    return times, iterations


if __name__ == "__main__":
    main()
