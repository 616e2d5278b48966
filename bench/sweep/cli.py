"""`python -m bench sweep`: the options and handler of the Monte Carlo noise sweep."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from bench.common.options import add_point_options, fractions, point_options, scale_sigma
from bench.common.progress import Progress
from bench.common.rules import RULE
from bench.sim.workspace import Workspace
from bench.sweep.executors import ExecutorSpec
from bench.sweep.experiment import (
    SIMULATORS,
    SweepConfig,
    SweepPaths,
    kept_outputs_note,
    log_levels,
    run_sweep,
)
from bench.sweep.table import format_table, worse_than_nominal
from calib.arguments import below_box_rotation, comma_list, positive_int, sigma, whole_number
from calib.errors import InputError
from calib.estimation.chain_procedure import CHAIN_MODELS
from calib.mechanism.chains.kinds import DEFAULT_MODELS
from calib.mechanism.design import MODELS
from calib.mechanism.frames import FRAME_KINDS
from calib.observations.tracker import TRACKER_KINDS

_floats = comma_list(float, "numbers")


def _positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = sigma(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _rotation(text: str) -> float:
    """argparse type: a workspace rotation half-range, >= 0 and below calib plan's limit."""
    return below_box_rotation(sigma(text), text)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The sweep's options (registered in bench.cli SUBCOMMANDS).

    Numbers are checked by argparse types (one-line error, exit 2); --trials and the
    noise levels are checked by SweepConfig, whose messages the sweep tests pin.
    """
    d, ws = SweepConfig(sigma_positions=(1e-5,)), Workspace()
    _add_output_options(p)
    _add_noise_options(p, d)
    _add_campaign_options(p, d)
    _add_machine_options(p, d, ws)
    _add_terms_options(p, d)
    _add_executor_options(p)


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """--out and --restart: where the sweep writes, and whether it resumes."""
    p.add_argument(
        "--out",
        required=True,
        help="output folder, created if missing (once the sweep runs): sweep.json, sweep.csv, "
        "sweep.rrd and the journal sweep.journal.jsonl (the same command on it again resumes)",
    )
    p.add_argument(
        "--restart",
        action="store_true",
        help="discard the journal in --out (an earlier or failed sweep's trials) and start "
        "afresh; an earlier sweep's sweep.json, sweep.csv and sweep.rrd stay until this "
        "sweep finishes and replaces them, so if it fails or is interrupted they are kept "
        "(the earlier configuration's) (default: resume from the journal)",
    )


def _add_noise_options(p: argparse.ArgumentParser, d: SweepConfig) -> None:
    """The noise levels swept, the tracker kind and its noise options, the encoders' noise."""
    levels = p.add_mutually_exclusive_group(required=True)
    levels.add_argument(
        "--noise-pos",
        type=_floats,
        metavar="LIST",
        help="tracker position sigmas [m], e.g. 1e-6,1e-5",
    )
    levels.add_argument(
        "--noise-pos-range",
        nargs=3,
        metavar=("FIRST", "LAST", "COUNT"),
        help="log-spaced tracker position sigmas [m]: first, last, count",
    )
    p.add_argument(
        "--rot-per-pos",
        type=_positive,
        default=None,
        metavar="RAD_PER_M",
        help="tracker orientation sigma per position sigma [rad/m] "
        f"(default {d.rotation_per_position:g}: 5 urad per um; not for --tracker points)",
    )
    p.add_argument(
        "--tracker",
        choices=TRACKER_KINDS,
        default=d.tracker,
        help="pose: the tracker measures a target frame's pose; points: a laser tracker reads "
        "--targets reflectors at hidden positions (drawn per draw), GLS alone, against the "
        "gauge-fixed bound of point data (default %(default)s)",
    )
    add_point_options(p, d.targets, d.target_sigma)
    p.add_argument(
        "--noise-dist",
        type=sigma,
        default=d.distance_coefficient,
        metavar="COEF",
        help="--tracker points: noise growing with range [m per m], the std per coordinate "
        "is the level's sigma + COEF * range (default %(default)s)",
    )
    p.add_argument(
        "--noise-enc",
        type=sigma,
        default=d.sigma_encoder,
        metavar="SIGMA",
        help="encoder noise sigma [m], the same at every level (default %(default)s)",
    )


def _add_campaign_options(p: argparse.ArgumentParser, d: SweepConfig) -> None:
    """Trials, poses, draws, validation poses, the model identified, the frame and the seed."""
    p.add_argument(
        "--trials", type=int, default=d.trials, help="trials per level (default %(default)s)"
    )
    p.add_argument(
        "--poses",
        type=comma_list(positive_int, "whole numbers >= 1"),
        default=d.poses,
        metavar="LIST",
        help="numbers of calibration poses, e.g. 30,60; each "
        + RULE
        + " (default "
        + ",".join(str(n) for n in d.poses)
        + ")",
    )
    p.add_argument(
        "--draws",
        type=positive_int,
        default=d.draws,
        help="hidden-error draws per number of poses (default %(default)s)",
    )
    p.add_argument(
        "--validation-poses",
        type=positive_int,
        default=d.validation_poses,
        metavar="M",
        help="fresh poses for the after-calibration pose error (default %(default)s)",
    )
    p.add_argument(
        "--architecture",
        choices=("ups", "pus", "rss"),
        default="ups",
        help="the machine: ups (legs), pus (carriages on rails, rods; --noise-enc in m) or rss "
        "(motor cranks, rods; --noise-enc in rad); pus and rss: pose tracker (default %(default)s)",
    )
    p.add_argument(
        "--model",
        type=int,
        choices=(*MODELS, *(m for models in CHAIN_MODELS.values() for m in models)),
        default=None,
        help="36: the joint centres a_i, b_i; 42: also the leg offsets L0_i; 48: also the leg "
        "scales s_i; PUS 54 or 60 (and drive scales), RSS 66 (default: 36, 54, 66)",
    )
    p.add_argument(
        "--frame",
        choices=FRAME_KINDS,
        default=d.frame,
        help="base: the tracker measures the platform frame in the base frame; tracker: it "
        "stands somewhere in the room and sees a target at a hidden offset on the platform, "
        "in its own frame (hidden, drawn per draw); both frames are identified and errors "
        "and bound are those of the gauge-fixed parameters (default %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=whole_number,
        default=d.seed,
        metavar="S",
        help="root seed of every draw (hidden errors, poses, noise) (default %(default)s)",
    )


def _add_machine_options(p: argparse.ArgumentParser, d: SweepConfig, ws: Workspace) -> None:
    """The hidden errors, the workspace sampled and the simulator."""
    p.add_argument(
        "--joint-error",
        type=sigma,
        default=d.joint_sigma,
        metavar="SIGMA",
        help="std of the hidden error of each joint-centre coordinate [m] (default %(default)s)",
    )
    p.add_argument(
        "--offset-error",
        type=sigma,
        default=d.offset_sigma,
        metavar="SIGMA",
        help="std of the hidden leg-offset errors [m]; needs --model 42 or 48 "
        "(default %(default)s)",
    )
    p.add_argument(
        "--scale-error",
        type=scale_sigma,
        default=d.scale_sigma,
        metavar="SIGMA",
        help="std of the hidden leg-scale errors s_i - 1 [-] (0.01 is 1 %%, at most 0.1); "
        "needs --model 48 (default %(default)s)",
    )
    p.add_argument(
        "--translation",
        type=sigma,
        default=ws.translation,
        metavar="M",
        help="workspace half-range of the sampled poses' x, y, z around home [m] "
        "(default %(default)s)",
    )
    p.add_argument(
        "--rotation",
        type=_rotation,
        default=ws.rotation,
        metavar="RAD",
        help="workspace half-range of the sampled poses' rotation-vector components around "
        "home [rad] (default %(default)s)",
    )
    p.add_argument(
        "--simulator",
        choices=SIMULATORS,
        default=d.simulator,
        help="mujoco: every pose settled by the simulated servos on the MuJoCo bench; "
        "analytic: encoder readings from the true inverse kinematics of the exact target "
        "poses (the paper's simulation, much faster) (default %(default)s)",
    )


def _add_terms_options(p: argparse.ArgumentParser, d: SweepConfig) -> None:
    """The hidden non-geometric terms of each scene and the terms GLS identifies."""
    for flag, default, metavar, text in (
        ("--thermal", d.thermal, "K_PER_K", "hidden per-leg thermal growth up to this [m/K]"),
        ("--temperature-drift", d.temperature_drift, "K", "warm-up along each campaign [K]"),
        ("--backlash", d.backlash, "M", "hidden per-leg lost motion up to this [m]"),
        (
            "--payload",
            d.payload,
            "KG",
            "a body of this mass on the platform, held by the "
            "legs' springs (needs --leg-stiffness and --simulator mujoco)",
        ),
        (
            "--leg-stiffness",
            d.leg_stiffness,
            "N_PER_M",
            "hidden per-leg springs in series "
            "with the drives, compliance in [0.25, 1] / N_PER_M, drawn per draw",
        ),
    ):
        p.add_argument(
            flag, type=sigma, default=default, metavar=metavar,
            help=f"{text} (bench.sim.terms; default %(default)g)",
        )  # fmt: skip
    p.add_argument(
        "--terms",
        default=d.terms,
        metavar="T[,T...]",
        help="non-geometric terms GLS identifies too (thermal, backlash, compliance), judged "
        "against the extended model's bound, per term (default: none)",
    )
    p.add_argument(
        "--payload-levels",
        type=fractions,
        default=d.payload_levels,
        metavar="F[,F...]",
        help="fractions of --payload cycled along each campaign (default 1)",
    )


def _add_executor_options(p: argparse.ArgumentParser) -> None:
    """Where the trials run: executor, pool size, Dask scheduler, trials per task."""
    p.add_argument(
        "--executor",
        choices=("serial", "local", "dask"),
        default="local",
        help="where trials run: in this process, a local process pool, or a Dask cluster "
        "(default %(default)s)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help="local pool processes (default: all cores): this one computes too, beside N - 1 "
        "workers",
    )
    p.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler address (implies dask)")
    p.add_argument(
        "--chunk",
        type=positive_int,
        default=4,
        metavar="N",
        help="trials per task; scheduling only, results do not depend on it (default %(default)s)",
    )


def config_from_args(args: argparse.Namespace) -> SweepConfig:
    """The SweepConfig of parsed arguments (raises InputError on bad values)."""
    if args.noise_pos_range:
        first, last, count = args.noise_pos_range
        try:
            levels = log_levels(float(first), float(last), int(count))
        except ValueError:
            raise InputError(
                "--noise-pos-range: expected FIRST LAST COUNT, got "
                + " ".join(args.noise_pos_range)
            ) from None
    else:
        levels = args.noise_pos
    workspace = Workspace(translation=args.translation, rotation=args.rotation)
    kind = str(args.architecture).upper()
    targets, target_sigma = point_options(args, SweepConfig.targets, SweepConfig.target_sigma)
    rot = args.rot_per_pos
    if rot is not None and args.tracker == "points":
        raise InputError("--rot-per-pos: a point tracker measures no orientation; leave it unset")
    return SweepConfig(
        sigma_positions=levels,
        rotation_per_position=SweepConfig.rotation_per_position if rot is None else rot,
        sigma_encoder=args.noise_enc,
        trials=args.trials,
        poses=args.poses,
        draws=args.draws,
        validation_poses=args.validation_poses,
        model=DEFAULT_MODELS[kind] if args.model is None else args.model,
        seed=args.seed,
        joint_sigma=args.joint_error,
        offset_sigma=args.offset_error,
        scale_sigma=args.scale_error,
        frame=args.frame,
        workspace=workspace,
        simulator=args.simulator,
        tracker=args.tracker,
        targets=targets,
        distance_coefficient=args.noise_dist,
        target_sigma=target_sigma,
        thermal=args.thermal,
        backlash=args.backlash,
        temperature_drift=args.temperature_drift,
        terms=args.terms,
        payload=args.payload,
        leg_stiffness=args.leg_stiffness,
        payload_levels=args.payload_levels,
        architecture=kind,
    )


def run(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    """Run the sweep; 0 on success, 130 when interrupted (finished trials are kept).

    User errors raise CalibError, which bench.cli turns into one line and exit code 2.
    """
    config = config_from_args(args)
    kind = "dask" if args.dask else args.executor
    spec = ExecutorSpec(kind, args.workers, args.dask)  # options first: a bad one makes nothing
    SweepPaths.prepared(args.out)  # the output rule (creates nothing), before any worker starts
    executor = spec.build()
    try:
        outcome = run_sweep(
            config, args.out, executor, Progress(stderr), chunk=args.chunk, restart=args.restart
        )
    except KeyboardInterrupt:
        paths = SweepPaths.in_folder(Path(args.out))
        note = kept_outputs_note(paths, args.restart)
        if paths.journal.exists():
            again = "without --restart " if args.restart else ""
            stderr.write(
                f"\ninterrupted: finished trials are kept in {paths.journal}; "
                f"run the same command again {again}to resume{note}\n"
            )
        else:
            stderr.write(f"\ninterrupted before any trial finished; no trial was kept{note}\n")
        return 130
    finally:
        executor.close()
    stdout.write(format_table(outcome.rows or []) + "\n")
    for line in worse_than_nominal(outcome.rows or []):
        stderr.write(f"warning: {line}\n")
    seconds = outcome.trial_seconds
    rate = f": {outcome.ran / seconds:.3g} trials/s" if outcome.ran and seconds > 0 else ""
    stdout.write(
        f"{outcome.ran} trials run ({outcome.resumed} resumed from the journal) on "
        f"{outcome.executor}{rate}\n"
        f"wrote {outcome.paths.json}, {outcome.paths.csv}, {outcome.paths.rrd}\n"
    )
    return 0
