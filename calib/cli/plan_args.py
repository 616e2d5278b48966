"""The arguments of `python -m calib plan` (calib.cli.plan runs them).

`add_plan_parser` adds the subcommand to a subparsers action made with
`parser_class=calib.arguments.StreamParser`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any, TextIO

from calib.arguments import below_box_rotation, comma_items, positive_int, sigma, whole_number
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.point_procedure import ASSUMED_POINT_NOISE
from calib.mechanism.design import MODELS
from calib.observations.tracker import TRACKER_KINDS
from calib.planning.candidates import DEFAULT_MAX_CONDITION, DEFAULT_STROKE_MARGIN
from calib.planning.chain_information import TRANSLATION_OF_RADIUS
from calib.planning.terms import DEFAULT_MIN_MOVE

# Without --translation the box is this fraction of the stroke length about home: on the
# default design, with the stroke margins and +-0.2 rad, about half of it is feasible.
TRANSLATION_OF_STROKE = 0.4
DEFAULT_ROTATION = 0.2  # [rad]

DESCRIPTION = """\
Choose calibration poses (D- or A-optimal exchange over candidates in a box about home)
and say what they buy, or evaluate an existing pose set.

Box: home is the nominal design's pose with every leg at mid-stroke; x, y, z within
+-translation of it, each rotation-vector component of R R_home^T within +-rotation.
Candidates (--candidates, half uniform in the box, half with coordinates on its faces)
are kept when every nominal leg command is inside the stroke less --stroke-margin at
each end and the condition number of J_x (1-norm, rotations scaled by the platform size;
10..50 inside a usual workspace) is at most --max-condition.

Criteria: d maximises det of the Fisher information (the parameters, with --frame
tracker also the frames, gauge-fixed); a minimises the predicted pose error averaged
over validation poses of the box, trace(S F^-1 S^T) with S = J_x^-1 dr/dtheta and
orientations weighted by the platform size. Exchange: modified Fedorov (Cook and
Nachtsheim 1980) with rank-6 Woodbury updates (3 per target for points), --restarts
starts (greedy, then random).

Reported per size: rms parameter std (joints and offsets), worst and rms predicted
position/orientation std over validation poses of the box (std = sqrt of the trace of
the 3x3 block), beside the median and 5th percentile of --random-sets random pose sets
of the same size from the same box (uniform)."""

EPILOG = """\
observability indices (--evaluate), from the singular values s_1 >= ... >= s_m of the
whitened identification Jacobian (6n x m, gauge-fixed with --frame tracker), n poses:
  O1 = (s_1 s_2 ... s_m)^(1/m) / sqrt(n)  Borm & Menq 1991, IJRR 10(1) (D-optimality)
  O2 = s_m / s_1                          Driels & Pathre 1990, J. Robotic Syst. 7(2)
  O3 = s_m                                Nahvi, Hollerbach & Hayward 1994, ICRA
  O4 = s_m^2 / s_1                        Nahvi & Hollerbach 1996, ICRA (noise
                                          amplification index)
  O5 = 1 / sum_i 1/s_i^2                  Sun & Hollerbach 2008, ICRA (A-optimality)
larger is better for all; the condition number is s_1 / s_m."""


def pose_counts(text: str) -> tuple[int, ...]:
    """argparse type: K or K1,K2,... (whole numbers >= 1, distinct)."""

    parts = comma_items(text)
    counts = []
    for part in parts:
        try:
            value = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected K or K1,K2,..., got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"pose counts must be >= 1, got {value}")
        counts.append(value)
    if len(set(counts)) != len(counts):
        raise argparse.ArgumentTypeError(f"pose counts repeat in {text!r}")
    return tuple(counts)


# The most of each count the planner holds in memory at once (each candidate or validation
# pose a 6 x P Jacobian, each random set a P x P information): 10^5 candidates take about
# 0.3 GB; a typo such as 10^9 would exhaust the memory before saying anything.
COUNT_LIMITS = {
    "--candidates": 100_000,
    "--random-sets": 10_000,
    "--validation": 100_000,
    "--restarts": 1_000,
    "--weakest": 100,
}


def _at_most(flag: str) -> Callable[[str], int]:
    """argparse type: a whole number from 1 to COUNT_LIMITS[flag]."""

    def parse(text: str) -> int:

        value = positive_int(text)
        if value > COUNT_LIMITS[flag]:
            raise argparse.ArgumentTypeError(f"at most {COUNT_LIMITS[flag]}, got {value}")
        return value

    return parse


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _margin(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 <= value < 0.5:
        raise argparse.ArgumentTypeError(f"must be a fraction in [0, 0.5), got {text}")
    return value


def _rotation(text: str) -> float:
    return below_box_rotation(_positive(text), text)


def add_plan_parser(sub: argparse._SubParsersAction[Any], out: TextIO, err: TextIO) -> None:
    """Add the `plan` subcommand to `sub` (made with parser_class=calib.arguments.StreamParser)."""

    p = sub.add_parser(
        "plan",
        help="plan calibration poses (D/A-optimal) or evaluate a pose set (O1-O5)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        out=out,
        err=err,
    )
    _add_files(p)
    _add_box(p)
    _add_identification(p)
    _add_counts(p)
    _add_noise(p)
    _add_terms(p)


def _add_files(p: argparse.ArgumentParser) -> None:
    """The nominal, the sizes to plan, the plan written, the poses evaluated and their frame."""
    p.add_argument("--nominal", required=True, help="nominal geometry JSON")
    p.add_argument(
        "--poses", type=pose_counts, metavar="K[,K...]", help="poses to plan (several: a table)"
    )
    p.add_argument(
        "--out",
        help="plan CSV to write (x,y,z,qw,qx,qy,qz,q1..q6: base-frame pose, nominal leg "
        "commands) and its .meta.json; with several sizes NAME.K<k>.csv per size",
    )
    p.add_argument("--evaluate", metavar="POSES.csv", help="score this plan or measurement CSV")
    p.add_argument(
        "--poses-frame",
        choices=("base", "tracker"),
        default="base",
        help="frame of the --evaluate poses: base (a plan, or base-frame measurements; "
        "encoders ignored) or tracker (tracker-frame measurements: the frames are "
        "registered from the encoders with the nominal geometry; needs --frame tracker)",
    )


def _add_box(p: argparse.ArgumentParser) -> None:
    """The pose box about home and the candidates' stroke margin and conditioning limit."""
    p.add_argument(
        "--translation",
        type=_positive,
        metavar="M",
        help=f"box half-width of x, y, z about home [m] (default {TRANSLATION_OF_STROKE} of "
        f"the stroke length; a PUS or RSS nominal: {TRANSLATION_OF_RADIUS} of the platform "
        "radius)",
    )
    p.add_argument(
        "--rotation",
        type=_rotation,
        metavar="RAD",
        default=DEFAULT_ROTATION,
        help=f"box half-width of each rotation-vector component [rad] (default {DEFAULT_ROTATION})",
    )
    p.add_argument(
        "--stroke-margin",
        type=_margin,
        default=DEFAULT_STROKE_MARGIN,
        metavar="F",
        help=f"stroke fraction kept free at each end (default {DEFAULT_STROKE_MARGIN})",
    )
    p.add_argument(
        "--max-condition",
        type=_positive,
        default=DEFAULT_MAX_CONDITION,
        metavar="C",
        help=f"conditioning limit on J_x (PUS, RSS: dr/dx) of every pose (default "
        f"{DEFAULT_MAX_CONDITION:g})",
    )


def _add_identification(p: argparse.ArgumentParser) -> None:
    """What is identified and how the poses are judged: model, frame, tracker, criterion."""
    p.add_argument(
        "--model",
        type=int,
        choices=(*MODELS, 54, 60, 66),
        default=None,
        help="a UPS nominal: 36 (default): joints a_i, b_i; 42: also leg offsets L0_i; 48: "
        "also leg scales s_i; a PUS nominal: 54 (default) or 60 (and drive scales); an RSS "
        "nominal: 66",
    )
    p.add_argument(
        "--frame",
        choices=("base", "tracker"),
        default="base",
        help="base (default): the tracker measures the platform frame in the base frame; "
        "tracker: it measures a target in its own frame and both frames are identified "
        "with the geometry (gauge-fixed information; planned for a tracker 3 m from the "
        "base along x and the target at the platform origin: the joints' information "
        "hardly depends on them)",
    )
    p.add_argument(
        "--tracker",
        choices=TRACKER_KINDS,
        default="pose",
        help="pose (default): a 6-DOF pose tracker; points: a point (laser) tracker measuring "
        "the --nominal JSON's targets, which are identified too (--noise-pos is then its "
        "per-coordinate sigma, default 10 um; --noise-rot does not apply; UPS only)",
    )
    p.add_argument(
        "--criterion",
        choices=("d", "a"),
        default="d",
        help="d: D-optimal on the parameters (default); a: A-optimal on the predicted "
        "pose error over validation poses of the box",
    )


def _add_counts(p: argparse.ArgumentParser) -> None:
    """Candidates, random sets, validation poses, restarts, weakest directions, the seed."""
    counts = (
        ("--candidates", 2000, "candidate poses drawn in the box"),
        ("--random-sets", 200, "random pose sets compared with, per size"),
        ("--validation", 200, "poses of each validation set (criterion a, report)"),
        ("--restarts", 4, "exchange starts: the greedy design, then random ones"),
        ("--weakest", 3, "weakest parameter directions shown by --evaluate"),
    )
    for flag, default, text in counts:
        p.add_argument(
            flag,
            type=_at_most(flag),
            default=default,
            metavar="N",
            help=f"{text} ({default}; at most {COUNT_LIMITS[flag]})",
        )
    p.add_argument(
        "--seed", type=whole_number, default=0, help="seed of every random draw (default 0)"
    )


def _add_noise(p: argparse.ArgumentParser) -> None:
    """The noise planned for (defaults per tracker)."""
    noise = p.add_argument_group(
        f"noise to plan for (pose tracker default: {ASSUMED_NOISE.describe()}; both tracker "
        "sigmas are positive, so the residual covariance is definite without an encoder "
        f"sigma. Point tracker default: {ASSUMED_POINT_NOISE.describe()})"
    )
    noise.add_argument("--noise-pos", type=sigma, metavar="M", help="tracker position sigma [m]")
    noise.add_argument(
        "--noise-rot", type=sigma, metavar="RAD", help="tracker orientation sigma [rad]"
    )
    noise.add_argument("--noise-enc", type=sigma, metavar="M", help="encoder sigma [m]")


def payload_levels(text: str) -> tuple[float, ...]:
    """argparse type: F1,F2,... fractions >= 0 of the nominal load's mass."""
    levels = [sigma(part) for part in comma_items(text)]  # each a finite number >= 0
    if len(set(levels)) != len(levels):
        raise argparse.ArgumentTypeError(f"payload levels repeat in {text!r}")
    return tuple(levels)


def _add_terms(p: argparse.ArgumentParser) -> None:
    """The non-geometric terms the plan covers (calib.planning.terms)."""
    terms = p.add_argument_group(
        "non-geometric terms: backlash plans both approach directions per leg and orders "
        "the rows so that the moves from row to row (the first from home) give them "
        '(dir1..dir6 columns); compliance weighs the leg forces of the nominal\'s "load" '
        "(mass column with --payload-levels); thermal is refused: temperatures are not known "
        "before the campaign. With --evaluate: the file's dir1..dir6 (else its encoders' "
        "moves in row order) and mass (else the load); random sets at --payload-levels"
    )
    terms.add_argument("--terms", metavar="T[,T...]", help="backlash and/or compliance")
    terms.add_argument(
        "--payload-levels",
        type=payload_levels,
        default=(),
        metavar="F[,F...]",
        help="fractions of the load's mass the poses are measured at (e.g. 0,0.5,1; rows "
        "grouped by level, ascending; written as the mass column)",
    )
    terms.add_argument(
        "--min-move",
        type=_positive,
        default=DEFAULT_MIN_MOVE,
        metavar="M",
        help="least move of a leg between consecutive rows for its direction of approach "
        f"to hold [m] (default {DEFAULT_MIN_MOVE:g}: well above a backlash of tens of um)",
    )
