"""`python -m bench run`: the options and handler of one calibration experiment.

User errors raise InputError, which bench.cli prints in one line (exit 2).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from bench.common.options import add_point_options, fractions, point_options, scale_sigma
from bench.common.rules import RULE
from calib.arguments import positive_int, sigma, whole_number
from calib.errors import InputError
from calib.warning_records import print_warnings

if TYPE_CHECKING:
    from bench.run.config import RunConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The run's options (registered in bench.cli SUBCOMMANDS), defaults from RunConfig."""
    from bench.run.config import RunConfig

    d = RunConfig()
    _add_poses_and_numbers(parser, d)
    _add_load_options(parser, d)
    _add_plan_options(parser)
    _add_tracker_options(parser, d)
    _add_model_options(parser, d)
    _add_output_options(parser, d)


def _add_poses_and_numbers(parser: argparse.ArgumentParser, d: RunConfig) -> None:
    """--poses, the seed, validation poses, the tracker's position noise, the hidden errors."""
    from bench.run.config import JOINT_SIGMA_NOTE

    numeric: tuple[tuple[str, Callable[[str], object], object, str, str], ...] = (
        ("--seed", whole_number, d.seed, "S", "master seed"),
        ("--validation", positive_int, d.validation, "M", "fresh validation poses"),
        (
            "--noise-pos",
            sigma,
            d.noise_pos,
            "SIGMA",
            "tracker position noise per axis [m] (of each reflector with --tracker points)",
        ),
        (
            "--noise-dist",
            sigma,
            d.noise_dist,
            "COEF",
            "--tracker points: noise growing with range [m per m], the std per coordinate "
            "is noise-pos + COEF * range",
        ),
        (
            "--joint-error",
            sigma,
            d.joint_sigma,
            "SIGMA",
            f"std of the hidden error of each joint-centre coordinate [m]; {JOINT_SIGMA_NOTE}",
        ),
        (
            "--offset-error",
            sigma,
            d.offset_sigma,
            "SIGMA",
            "std of the hidden leg-offset errors [m]; needs --model 42 or 48, which identify them",
        ),
        (
            "--scale-error",
            scale_sigma,
            d.scale_sigma,
            "SIGMA",
            "std of the hidden leg-scale errors s_i - 1 [-] (drive pitch, encoder "
            "counts-to-metres; 0.01 is 1 %%, at most 0.1); needs --model 48, which identifies them",
        ),
        ("--thermal", sigma, d.thermal, "K_PER_K", "hidden per-leg thermal growth up to this "
         "[m/K] (bench.sim.terms)"),
        ("--temperature-drift", sigma, d.temperature_drift, "K", "warm-up along the campaign "
         "[K], written as the CSV column temp"),
        ("--noise-temp", sigma, d.noise_temp, "K", "temperature sensor noise [K]"),
        ("--backlash", sigma, d.backlash, "M", "hidden per-leg lost motion up to this [m] "
         "between the drive (the encoder) and the leg; directions written as dir1..dir6"),
    )  # fmt: skip
    parser.add_argument(
        "--poses",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"random calibration poses, {RULE} (default {d.poses}; with --plan or "
        "--plan-poses the plan's size; --architecture pus|rss: planned in the run, "
        "bench.run.chain_poses)",
    )
    for flag, kind, default, metavar, text in numeric:
        parser.add_argument(
            flag, type=kind, default=default, metavar=metavar, help=f"{text} (default %(default)g)"
        )


def _add_load_options(parser: argparse.ArgumentParser, d: RunConfig) -> None:
    """--payload, --leg-stiffness, --payload-levels (the loaded machine, bench.sim.load) and
    --pose-seed (the same machine on other poses)."""
    for flag, default, metavar, text in (
        ("--payload", d.payload, "KG", "a body of this mass on the platform, gravity on it "
         "(the nominal's load; needs --leg-stiffness)"),
        ("--leg-stiffness", d.leg_stiffness, "N_PER_M", "hidden per-leg springs in series "
         "with the drives, compliance 1/k_i in [0.25, 1] / N_PER_M (mjcf.compliance)"),
    ):  # fmt: skip
        parser.add_argument(
            flag, type=sigma, default=default, metavar=metavar,
            help=f"{text} (default %(default)g)",
        )  # fmt: skip
    parser.add_argument(
        "--pose-seed",
        type=whole_number,
        default=None,
        metavar="S",
        help="calibration poses from this seed instead of --seed's: the same machine "
        "measured on other poses (a held-out campaign)",
    )
    parser.add_argument(
        "--payload-levels",
        type=fractions,
        default=d.payload_levels,
        metavar="F[,F...]",
        help="fractions of --payload cycled along the campaign, written as the CSV column "
        "mass (default 1)",
    )


def _add_plan_options(parser: argparse.ArgumentParser) -> None:
    """--plan and --plan-poses: calibration poses from a plan instead of random ones."""
    plan = parser.add_mutually_exclusive_group()
    plan.add_argument(
        "--plan",
        type=Path,
        default=None,
        metavar="PLAN.csv",
        help="command the poses of a plan CSV (`python -m calib plan`) instead of random "
        "ones, through the nominal IK; validation poses stay random. Refused: rows whose q "
        "columns are not the nominal IK of their pose (a plan for another design), outside "
        "the stroke, or unreachable. The table and summary set the planner's predicted "
        "accuracy beside the achieved one",
    )
    plan.add_argument(
        "--plan-poses",
        type=positive_int,
        default=None,
        metavar="K",
        help="plan K D-optimal calibration poses in the run (calib.planning.poses, over the "
        "workspace box, for the run's noise, model, frame and tracker) and command them "
        "as --plan does; the plan goes to <stem>.plan.csv",
    )


def _add_tracker_options(parser: argparse.ArgumentParser, d: RunConfig) -> None:
    """The tracker's orientation noise, the tracker kind and a point tracker's reflectors."""
    from bench.sim.sensors import TrackerModel
    from calib.observations.tracker import TRACKER_KINDS

    parser.add_argument(
        "--noise-rot",
        type=sigma,
        default=None,
        metavar="SIGMA",
        help="tracker orientation noise per axis [rad] (default "
        f"{TrackerModel().orientation_sigma:g}; a point tracker measures no orientation)",
    )
    parser.add_argument(
        "--tracker",
        choices=TRACKER_KINDS,
        default=d.tracker,
        help="pose: the tracker measures the pose of a target frame; points: a laser tracker "
        "reads the positions of --targets reflectors on the platform (hidden positions, "
        "their nominal ones in <stem>.nominal.json), identified with the geometry "
        "(methods gls, gls-robust) (default %(default)s)",
    )
    add_point_options(parser, d.targets, d.target_sigma)


def _add_model_options(parser: argparse.ArgumentParser, d: RunConfig) -> None:
    """Gravity, the model identified, the measuring frame and the method."""
    from calib.cli.main import CHAIN_MODELS
    from calib.estimation.methods import METHODS, POINT_METHODS, describe_methods
    from calib.mechanism.design import MODELS
    from calib.mechanism.frames import FRAME_KINDS

    parser.add_argument(
        "--gravity",
        action=argparse.BooleanOptionalAction,
        default=d.gravity,
        help="simulate gravity; off by default: the pure geometric case, where noise-free "
        "data gives the hidden parameters back to round-off (with gravity the platform "
        "sags under the servo stiffness, a non-geometric error)",
    )
    parser.add_argument(
        "--architecture",
        choices=("ups", "pus", "rss"),
        default="ups",
        help="the machine: ups (legs whose length is the actuator), pus (carriages on "
        "rails, fixed rods) or rss (motor cranks, rods); pus and rss take the reference "
        "machine, poses in the base frame, and write the table and summary (no recording "
        "yet) (default %(default)s)",
    )
    parser.add_argument(
        "--model",
        type=int,
        choices=(*MODELS, *CHAIN_MODELS),
        default=None,
        help="parameters to identify: 36, the joint centres a_i, b_i; 42, also the leg "
        "offsets L0_i; 48, also the leg scales s_i; PUS 54 (joints, rails, rods) or 60 "
        "(and drive scales), RSS 66 (default: 36, 54, 66 by the architecture)",
    )
    parser.add_argument(
        "--frame",
        choices=FRAME_KINDS,
        default=d.frame,
        help="base: the tracker measures the platform frame in the base frame (the ideal "
        "instrument); tracker: it stands somewhere in the room (hidden, seeded) and "
        "measures a target fixed to the platform at a hidden offset, in its own frame; "
        "both frames are identified and the geometry is reported in the gauge of "
        "DESIGN.md (default %(default)s)",
    )
    parser.add_argument(
        "--method",
        choices=sorted(METHODS),
        default=d.method,
        help=f"identification method: {describe_methods()}; a point tracker takes "
        f"{' or '.join(POINT_METHODS)} (default %(default)s)",
    )


def _add_output_options(parser: argparse.ArgumentParser, d: RunConfig) -> None:
    """--save and --summary: the recording (its stem names every file) and the summary."""
    parser.add_argument(
        "--terms",
        default=d.terms,
        metavar="T[,T...]",
        help="non-geometric terms identified too: thermal, backlash, compliance (calib "
        "identify --terms; "
        "default: none)",
    )
    parser.add_argument(
        "--save",
        default=str(d.recording),
        metavar="FILE.rrd",
        help="recording to write; the measurement CSV, nominal and result JSON go beside "
        "it with the same stem (default %(default)s)",
    )
    parser.add_argument(
        "--summary",
        default=None,
        metavar="FILE.json",
        help="summary JSON to write (default: beside the recording, <stem>.summary.json)",
    )


def _file_name(option: str, text: str, suffix: str) -> Path:
    """The path of an output option, or InputError: empty, or not ending in `suffix`."""
    if not text.strip():
        raise InputError(f"{option}: empty path; give a {suffix} file name")
    path = Path(text)
    if path.suffix != suffix:
        raise InputError(f"{option}: expected a {suffix} file name, got {text!r}")
    return path


def handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.common.progress import Progress
    from bench.run.config import RunConfig
    from bench.run.experiment import run_experiment

    save = _file_name("--save", args.save, ".rrd")
    summary = None if args.summary is None else _file_name("--summary", args.summary, ".json")
    if args.architecture != "ups":
        from bench.run.chain_cli import handle_chains

        return handle_chains(args, save, summary, out, err)
    if args.model is not None and args.model > 48:
        raise InputError(
            f"--model: {args.model} is a PUS or RSS model; --architecture ups takes 36, 42 or 48"
        )
    d = RunConfig()
    targets, target_sigma = point_options(args, d.targets, d.target_sigma)
    plan = None
    if args.plan is not None:
        from bench.run.campaign import read_plan
        from calib.mechanism.design import default_design

        plan = read_plan(args.plan, default_design())
    size = len(plan) if plan is not None else args.plan_poses
    if args.poses is not None and size is not None and args.poses != size:
        given = f"--plan {args.plan} has" if plan is not None else "--plan-poses plans"
        raise InputError(f"--poses: {given} {size} poses, not {args.poses}; drop --poses")
    config = RunConfig(
        seed=args.seed,
        poses=d.poses if args.poses is None else args.poses,
        validation=args.validation,
        noise_pos=args.noise_pos,
        noise_rot=args.noise_rot,
        gravity=args.gravity,
        model=d.model if args.model is None else args.model,
        method=args.method,
        joint_sigma=args.joint_error,
        offset_sigma=args.offset_error,
        scale_sigma=args.scale_error,
        frame=args.frame,
        tracker=args.tracker,
        targets=targets,
        target_sigma=target_sigma,
        noise_dist=args.noise_dist,
        recording=save,
        summary=summary,
        plan=plan,
        plan_poses=args.plan_poses,
        thermal=args.thermal,
        backlash=args.backlash,
        temperature_drift=args.temperature_drift,
        noise_temp=args.noise_temp,
        terms=args.terms,
        payload=args.payload,
        leg_stiffness=args.leg_stiffness,
        payload_levels=args.payload_levels,
        pose_seed=args.pose_seed,
    )
    result = run_experiment(config, Progress(err))
    ident = result.identification
    out.write(f"{ident.describe()}\n")
    for note in ident.notes[:1]:  # what the estimator weighted by
        out.write(f"{note}\n")
    if ident.adequacy is not None:
        out.write(f"{ident.adequacy.describe()}\n")
    print_warnings(err, ident.warnings)  # as `calib identify` prints them: one line each
    out.write("\n")
    out.write(result.table)
    out.write("\n")
    for kind, path in () if result.files is None else result.files.items():
        out.write(f"wrote {kind}: {path}\n")
    return 0
