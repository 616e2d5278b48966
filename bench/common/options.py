"""Command-line options that `bench run` and `bench sweep` share (argparse types, the
point-tracker options and their check)."""

from __future__ import annotations

import argparse

from calib.arguments import positive_int, sigma
from calib.errors import InputError


def scale_sigma(text: str) -> float:
    """argparse type: a leg-scale error std, a finite number in [0, MAX_SCALE_SIGMA]."""
    from bench.sim.real import MAX_SCALE_SIGMA

    value = sigma(text)
    if value > MAX_SCALE_SIGMA:
        raise argparse.ArgumentTypeError(
            f"at most {MAX_SCALE_SIGMA:g} (a leg scale is a drive error near 1), got {text}"
        )
    return value


def add_point_options(parser: argparse.ArgumentParser, targets: int, sigma_m: float) -> None:
    """--targets and --target-error, which only a point tracker takes (see point_options).

    Their defaults are None, so that giving one without `--tracker points` is refused
    rather than ignored; `targets` and `sigma_m` [m] are the values used when not given.
    """
    parser.add_argument(
        "--targets",
        type=positive_int,
        default=None,
        metavar="M",
        help=f"--tracker points: reflectors on the platform (default {targets})",
    )
    parser.add_argument(
        "--target-error",
        type=sigma,
        default=None,
        metavar="SIGMA",
        help="--tracker points: std of the error of the reflectors' nominal positions [m] "
        f"(default {sigma_m:g})",
    )


def point_options(args: argparse.Namespace, targets: int, sigma_m: float) -> tuple[int, float]:
    """(targets, target error [m]) of parsed arguments; InputError when given without
    `--tracker points`."""
    if args.tracker != "points":
        for flag, value in (("--targets", args.targets), ("--target-error", args.target_error)):
            if value is not None:
                raise InputError(
                    f"{flag}: only a point tracker has reflectors; add --tracker points"
                )
    return (
        targets if args.targets is None else args.targets,
        sigma_m if args.target_error is None else args.target_error,
    )


def fractions(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated fractions in [0, 1]."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0,0.5,1, got {text!r}") from None
    if not all(0 <= v <= 1 for v in values):
        raise argparse.ArgumentTypeError(f"fractions must be in [0, 1], got {text}")
    return values
