"""Speed of point-tracker identification per chain kind against the UPS path, in one run.

    python benchmarks/bench_chain_points.py [--poses 100] [--targets 3] [--repeat 5] [--seed 0]

N poses drawn as `bench run` draws calibration poses (bench.measure.campaign.sample_poses)
of a machine with a hidden 1 mm / 1 mrad error in every parameter, M reflectors read in
the tracker's frame with 10 um of noise; GLS through the one core from the nominal.
Baseline: UPS model 48 through calib.estimation.point_problem.PointObservations (the
production path, calib.mechanism.fk's forward kinematics). Then UPS 48 through the chain
point model (calib.estimation.chain_points: the generic ChainSet path), PUS 54 and 60,
RSS 66, each with its ratio to the baseline. Best of K interleaved rounds.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.measure.campaign import sample_poses
from benchmarks.bench_chains import interleaved
from calib.estimation.chain_points import ChainPointObservations
from calib.estimation.core import identify
from calib.estimation.paper import SolverOptions
from calib.estimation.point_problem import PointObservations
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, PointNoise
from calib.threads import pin_blas_threads

NOISE = PointNoise(10e-6, 0.0, 0.0)
TRACKER = Transform(np.array([1.5, -0.4, 0.3]), rotvec_to_matrix(np.array([0.1, -0.2, 2.0])))


def campaign(nominal: ChainSet, n: int, k: int, seed: int) -> tuple[PointMeasurements, np.ndarray]:
    """n noisy point readings of k reflectors on `nominal` with a seeded hidden error, and
    the reflectors (k, 3) [m]."""
    rng = np.random.default_rng(seed)
    true = nominal.with_theta(nominal.to_theta() + rng.normal(0.0, 1e-3, nominal.model))
    p, R = sample_poses(true, n, rng)
    q = true.inverse_kinematics(p, R)
    radius = float(np.max(np.linalg.norm(nominal.platform_joints, axis=1)))
    c = rng.uniform(-0.8, 0.8, (k, 3)) * radius
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ TRACKER.rotation.T + TRACKER.position
    return PointMeasurements(y + rng.normal(0.0, NOISE.sigma_point, y.shape), q), c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--targets", type=int, default=3)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    pin_blas_threads()
    opts = SolverOptions()
    ups = UpsChains(default_design(), 48)
    m_ups, c_ups = campaign(ups, args.poses, args.targets, args.seed)
    baseline = PointObservations(ups.design, m_ups, 48, NOISE, c_ups, True)
    work: dict[str, Callable[[], object]] = {
        "UPS 48 (PointObservations)": partial(identify, baseline, opts),
        "UPS 48 (chain points)": partial(
            identify, ChainPointObservations(ups, m_ups, NOISE, c_ups, True), opts
        ),
    }
    kinds: dict[str, ChainSet] = {
        "PUS 54": PusChains(default_pus_design(), 54),
        "PUS 60": PusChains(default_pus_design(), 60),
        "RSS 66": RssChains(rss_design()),
    }
    for name, chains in kinds.items():
        m, c = campaign(chains, args.poses, args.targets, args.seed)
        work[name] = partial(identify, ChainPointObservations(chains, m, NOISE, c, True), opts)
    times = interleaved(args.repeat, work)
    base = times["UPS 48 (PointObservations)"]
    print(
        f"point identification of {args.poses} poses x {args.targets} reflectors "
        f"(tracker frame), best of {args.repeat} rounds"
    )
    for name, t in times.items():
        print(f"  {name:28s} {t * 1e3:8.1f} ms   ratio to UPS {t / base:5.2f}")


if __name__ == "__main__":
    main()
