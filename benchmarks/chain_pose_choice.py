"""What a PUS or RSS run's calibration poses buy: planned (the default) against random.

    python benchmarks/chain_pose_choice.py [--seeds 5] [--poses 50] [--frame base]

Runs `bench run --architecture pus|rss` (bench.run.chain_run) per seed twice on the same
hidden machine and noise seed: with the default planned poses (bench.run.chain_poses:
D-optimal over +-0.3 of the platform radius, +-0.2 rad) and with the random poses of
bench.measure.campaign (+-10 % of the radius, +-0.1 rad, the default before). Printed per
architecture: the median over seeds of the identification's condition number (whitened
Jacobian) and of the after-calibration parameter error RMS per group (lengths mm,
directions and angles mrad, scales ppm), each choice's, and random over planned.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.common.threads import pin_threads
from bench.run.chain_run import ChainRunConfig, run_chain_experiment
from calib.mechanism.chains.kinds import DEFAULT_MODELS


def _figures(config: ChainRunConfig) -> dict[str, float]:
    """Condition number and after-calibration parameter error RMS per group of one run."""
    result, _, files = run_chain_experiment(config)
    ident = result.identification
    summary = json.loads(files["summary"].read_text())
    out = {"condition": float(ident.condition_number) if ident is not None else float("nan")}
    for group, figures in summary["figures"]["parameters"].items():
        out[f"{group} [{figures['unit']}]"] = float(figures["after"]["rms"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--poses", type=int, default=50)
    parser.add_argument("--frame", choices=("base", "tracker"), default="base")
    args = parser.parse_args()
    pin_threads()
    with tempfile.TemporaryDirectory() as folder:
        for kind in ("PUS", "RSS"):
            rows: dict[str, dict[str, list[float]]] = {"planned": {}, "random": {}}
            for seed in range(args.seeds):
                for choice in rows:
                    config = ChainRunConfig(
                        kind, DEFAULT_MODELS[kind], seed=seed, poses=args.poses,
                        frame=args.frame, pose_choice=choice,
                        recording=Path(folder) / f"{kind}{seed}{choice}" / "run.rrd",
                    )  # fmt: skip
                    for key, value in _figures(config).items():
                        rows[choice].setdefault(key, []).append(value)
            print(f"{kind}, {args.poses} poses, frame {args.frame}, median of {args.seeds} seeds")
            print(f"  {'':<34}{'planned':>12}{'random':>12}{'random/planned':>16}")
            for key in rows["planned"]:
                p, r = (float(np.median(rows[c][key])) for c in ("planned", "random"))
                print(f"  {key:<34}{p:>12.4g}{r:>12.4g}{r / p:>16.3g}")


if __name__ == "__main__":
    main()
