"""`bench run --architecture pus|rss`: the options a chain experiment takes, and its output.

The options of `bench run` that describe a UPS-only feature (terms, loads, plans,
gravity, leg offsets) are refused by name, one line each,
before anything runs; the run is bench.run.chain_run's.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from bench.common.options import point_options
from bench.run.chain_run import ChainRunConfig, run_chain_experiment
from bench.sim.sensors import TrackerModel
from calib.errors import InputError
from calib.estimation.point_instrument import minimum_poses_of
from calib.mechanism.chains.kinds import DEFAULT_MODELS
from calib.warning_records import print_warnings

# (dest, option, the value that means "not asked for"): UPS-only so far.
_UPS_ONLY = (
    ("plan", "--plan", None),
    ("plan_poses", "--plan-poses", None),
    ("terms", "--terms", ""),
    ("payload", "--payload", 0.0),
    ("leg_stiffness", "--leg-stiffness", 0.0),
    ("thermal", "--thermal", 0.0),
    ("backlash", "--backlash", 0.0),
    ("temperature_drift", "--temperature-drift", 0.0),
    ("noise_temp", "--noise-temp", 0.0),
    ("offset_error", "--offset-error", 0.0),
    ("gravity", "--gravity", False),
    ("pose_seed", "--pose-seed", None),
)


def chain_config(args: argparse.Namespace, save: Path, summary: Path | None) -> ChainRunConfig:
    """The chain experiment of the parsed options; InputError naming a UPS-only option."""
    kind = str(args.architecture).upper()
    for dest, option, idle in _UPS_ONLY:
        if getattr(args, dest, idle) != idle:
            raise InputError(f"{option}: not supported with --architecture {args.architecture} yet")
    model = DEFAULT_MODELS[kind] if args.model is None else int(args.model)
    rotation = TrackerModel().orientation_sigma if args.noise_rot is None else args.noise_rot
    d = ChainRunConfig(kind, model)
    targets, target_sigma = point_options(args, d.targets, d.target_sigma)
    poses = 50 if args.poses is None else args.poses
    if args.tracker == "points":
        if args.method == "paper":
            raise InputError(
                "--method: paper needs full poses; a point tracker takes gls or gls-robust"
            )
        # One pose more than the identification needs, as for UPS (bench.run.config).
        need = minimum_poses_of(model, targets, args.frame) + 1
        if poses < need:
            raise InputError(
                f"--poses: model {model} with {targets} target(s) in the {args.frame} frame "
                f"needs at least {need} calibration poses (one more than the identification "
                f"needs), got {poses}"
            )
    return ChainRunConfig(
        architecture=kind, model=model, method=args.method, seed=args.seed,
        poses=poses, validation=args.validation,
        noise_pos=args.noise_pos, noise_rot=rotation, joint_sigma=args.joint_error,
        scale_sigma=args.scale_error, recording=save, summary=summary, frame=args.frame,
        tracker=args.tracker, targets=targets, target_sigma=target_sigma,
        noise_dist=args.noise_dist,
    )  # fmt: skip


def handle_chains(
    args: argparse.Namespace, save: Path, summary: Path | None, out: TextIO, err: TextIO
) -> int:
    """Run the chain experiment; print what `bench run` prints."""
    config = chain_config(args, save, summary)
    result, table, files = run_chain_experiment(config)
    out.write(result.summary + "\n")
    print_warnings(err, result.warnings)
    out.write("\n" + table + "\n")
    for kind, path in files.items():
        out.write(f"wrote {kind}: {path}\n")
    return 0
