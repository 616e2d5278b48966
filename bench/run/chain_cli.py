"""`bench run --architecture pus|rss`: the options a chain experiment takes, and its output.

The options of `bench run` that describe a UPS-only feature (terms, loads, gravity, leg
offsets) are refused by name, one line each, before anything runs; the run is
bench.run.chain_run's, with a pose or a point tracker (`--tracker points`). Its
calibration poses are planned in the run by default (bench.run.chain_poses;
`--plan-poses K` is `--poses K`), or a plan CSV's (`--plan`, made for the run's nominal
machine).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from bench.common.options import point_options
from bench.run.campaign import read_plan
from bench.run.chain_run import ChainRunConfig, run_chain_experiment
from bench.sim.chain_parameters import nominal_chains
from bench.sim.sensors import TrackerModel
from calib.errors import InputError
from calib.estimation.point_instrument import minimum_poses_of
from calib.mechanism.chains.kinds import DEFAULT_MODELS
from calib.warning_records import print_warnings

# (dest, option, the value that means "not asked for"): UPS-only so far.
_UPS_ONLY = (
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


def _check_point_run(args: argparse.Namespace, model: int, targets: int, poses: int) -> None:
    """InputError when a point-tracker run cannot identify: the paper's method, or fewer
    poses than the identification needs plus one (as for UPS, bench.run.config)."""
    if args.method == "paper":
        raise InputError(
            "--method: paper needs full poses; a point tracker takes gls or gls-robust"
        )
    need = minimum_poses_of(model, targets, args.frame) + 1
    if poses < need:
        raise InputError(
            f"--poses: model {model} with {targets} target(s) in the {args.frame} frame "
            f"needs at least {need} calibration poses (one more than the identification "
            f"needs), got {poses}"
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
    plan = None
    if args.plan is not None:
        plan = read_plan(args.plan, nominal_chains(kind, model))
    size = len(plan) if plan is not None else args.plan_poses
    if args.poses is not None and size is not None and args.poses != size:
        given = f"--plan {args.plan} has" if plan is not None else "--plan-poses plans"
        raise InputError(f"--poses: {given} {size} poses, not {args.poses}; drop --poses")
    poses = size if size is not None else 50 if args.poses is None else args.poses
    if args.tracker == "points":
        _check_point_run(args, model, targets, poses)
    return ChainRunConfig(
        architecture=kind, model=model, method=args.method, seed=args.seed,
        poses=poses, validation=args.validation, plan=plan,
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
