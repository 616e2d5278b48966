"""`python -m bench sweep`: the options and handler of the Monte Carlo noise sweep."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TextIO, TypeVar

from bench.executors import ExecutorSpec
from bench.progress import Progress
from bench.sweep import (
    SIMULATORS,
    SweepConfig,
    SweepOutcome,
    SweepPaths,
    log_levels,
    run_sweep,
)
from bench.workspace import Workspace
from calib.errors import InputError

T = TypeVar("T")


def _comma_list(kind: Callable[[str], T], what: str) -> Callable[[str], tuple[T, ...]]:
    """argparse type: comma-separated values of `kind` (`what` names them in the error)."""

    def parse(text: str) -> tuple[T, ...]:
        try:
            return tuple(kind(v) for v in text.split(",") if v.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what}, got {text!r}"
            ) from None

    return parse


_floats = _comma_list(float, "numbers")
_ints = _comma_list(int, "integers")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The sweep's options (registered in bench.cli SUBCOMMANDS)."""
    p.add_argument("--out", required=True, help="output folder (rerun on it to resume)")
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
        type=float,
        default=5.0,
        help="tracker orientation sigma per position sigma [rad/m] (default 5: 5 urad per um)",
    )
    p.add_argument("--noise-enc", type=float, default=0.0, help="encoder sigma [m] (default 0)")
    p.add_argument("--trials", type=int, default=20, help="trials per level (default 20)")
    p.add_argument("--poses", type=_ints, default=(60,), help="numbers of poses, e.g. 30,60")
    p.add_argument("--draws", type=int, default=1, help="hidden-error draws (default 1)")
    p.add_argument("--validation-poses", type=int, default=20)
    p.add_argument("--model", type=int, choices=(36, 42), default=36)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--joint-error", type=float, default=1e-3, help="std of the hidden joint errors [m]"
    )
    p.add_argument(
        "--offset-error", type=float, default=0.0, help="std of the hidden L0 errors [m] (42)"
    )
    p.add_argument("--translation", type=float, default=Workspace().translation, help="[m]")
    p.add_argument("--rotation", type=float, default=Workspace().rotation, help="[rad]")
    p.add_argument("--simulator", choices=SIMULATORS, default="mujoco")
    p.add_argument("--executor", choices=("serial", "local", "dask"), default="local")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: cores)")
    p.add_argument("--dask", metavar="ADDRESS", help="Dask scheduler address (implies dask)")
    p.add_argument("--chunk", type=int, default=4, help="trials per task (scheduling only)")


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
    return SweepConfig(
        sigma_positions=levels,
        rotation_per_position=args.rot_per_pos,
        sigma_encoder=args.noise_enc,
        trials=args.trials,
        poses=args.poses,
        draws=args.draws,
        validation_poses=args.validation_poses,
        model=args.model,
        seed=args.seed,
        joint_sigma=args.joint_error,
        offset_sigma=args.offset_error,
        workspace=workspace,
        simulator=args.simulator,
    )


def format_table(outcome: SweepOutcome) -> str:
    """A console summary in um (parameters, validation) and urad."""
    head = (
        f"{'poses':>5} {'sigma_p um':>10} {'estimator':>9} {'RMSE um':>10} {'bound um':>10} "
        f"{'ratio':>6} {'z RMS':>6} {'val pos um':>10} {'val rot urad':>12}"
    )
    lines = [head]
    for r in outcome.rows or []:
        lines.append(
            f"{r['n_poses']:>5} {r['sigma_position'] * 1e6:>10.4g} {r['estimator']:>9} "
            f"{r['rmse'] * 1e6:>10.4g} {r['bound_std'] * 1e6:>10.4g} {r['ratio']:>6.3f} "
            f"{r['z_rms']:>6.3f} {r['val_position_rms'] * 1e6:>10.4g} "
            f"{r['val_rotation_rms'] * 1e6:>12.4g}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    """Run the sweep; 0 on success, 130 when interrupted (finished trials are kept).

    User errors raise CalibError, which bench.cli turns into one line and exit code 2.
    """
    config = config_from_args(args)
    kind = "dask" if args.dask else args.executor
    executor = ExecutorSpec(kind, args.workers, args.dask).build()
    try:
        outcome = run_sweep(config, args.out, executor, Progress(stderr), chunk=max(1, args.chunk))
    except KeyboardInterrupt:
        journal = SweepPaths.in_folder(Path(args.out)).journal
        stderr.write(
            f"\ninterrupted: finished trials are kept in {journal}; "
            "run the same command again to resume\n"
        )
        return 130
    finally:
        executor.close()
    stdout.write(format_table(outcome) + "\n")
    rate = (
        f": {outcome.ran / outcome.trial_seconds:.3g} trials/s"
        if outcome.ran and outcome.trial_seconds > 0
        else ""
    )
    stdout.write(
        f"{outcome.ran} trials run ({outcome.resumed} resumed from the journal) on "
        f"{outcome.executor}{rate}\n"
        f"wrote {outcome.paths.json}, {outcome.paths.csv}, {outcome.paths.rrd}\n"
    )
    return 0
