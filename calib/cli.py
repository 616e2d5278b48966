"""Command line of the calibration package.

    python -m calib identify --nominal N.json --measurements M.csv --out R.json
                             [--model 36|42] [--method paper]

User errors print `error: <message>` on one line to stderr and exit with code 2;
no output file is written then (results are written atomically, last).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TextIO, cast

import numpy as np

from calib.errors import CalibError, InputError
from calib.geometry import Design, Model
from calib.geometry_io import read_design
from calib.kinematics import leg_lengths
from calib.measurements import Measurements, read_csv
from calib.methods import METHODS
from calib.result import write_result

# A measured leg length (L0 + q) further than this fraction from the length the nominal
# design gives at the measured pose is not a geometric error but a wrong file, unit
# (mm vs m) or leg order: real joint errors are a few per mille of a leg at most.
PLAUSIBLE_LENGTH_MISMATCH = 0.25


class _Parser(argparse.ArgumentParser):
    """argparse that writes its messages to injected streams and exits with code 2."""

    def __init__(self, *args: object, out: TextIO, err: TextIO, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._out, self._err = out, err

    def _print_message(self, message: str, file: object = None) -> None:
        if message:
            (self._err if file is sys.stderr else self._out).write(message)


def _build_parser(out: TextIO, err: TextIO) -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m calib", description=__doc__.splitlines()[0], out=out, err=err)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    ident = sub.add_parser(
        "identify",
        help="identify the geometric parameters from measurements",
        out=out,
        err=err,
    )
    ident.add_argument("--nominal", required=True, help="nominal geometry JSON")
    ident.add_argument("--measurements", required=True, help="measurement CSV")
    ident.add_argument("--out", required=True, help="result JSON to write")
    ident.add_argument("--model", type=int, choices=(36, 42), default=36)
    ident.add_argument("--method", choices=sorted(METHODS), default="paper")
    return parser


def check_consistent(design: Design, m: Measurements, source: str) -> None:
    """Raise InputError when measured leg lengths are implausible for the nominal design."""
    measured = m.encoders + design.leg_offsets[None, :]
    nominal = leg_lengths(design, m.positions, m.rotations)
    mismatch = np.abs(measured - nominal) / nominal
    bad = np.argwhere(mismatch > PLAUSIBLE_LENGTH_MISMATCH)
    if bad.size:
        row, leg = int(bad[0, 0]), int(bad[0, 1])  # the first offender in file order
        raise InputError(
            f"{source}: data row {row + 1}, column q{leg + 1}: leg length L0+q ="
            f" {measured[row, leg]:.6g} m but the nominal design gives"
            f" {nominal[row, leg]:.6g} m at the measured pose (off by more than"
            f" {PLAUSIBLE_LENGTH_MISMATCH:.0%}; wrong units, file or leg order?)"
        )


def _identify(args: argparse.Namespace, out: TextIO) -> None:
    nominal = read_design(args.nominal)
    measurements = read_csv(args.measurements)
    check_consistent(nominal, measurements, str(args.measurements))
    result = METHODS[args.method](nominal, measurements, cast(Model, args.model))
    write_result(result, args.out)
    out.write(
        f"identified {result.model} parameters ({args.method}) from {len(measurements)} poses:"
        f" {result.iterations} iterations, status {result.status},"
        f" residual RMS {result.residual_rms * 1e6:.6g} um,"
        f" condition number {result.condition_number:.4g}\n"
        f"wrote {args.out}\n"
    )


def main(
    argv: Sequence[str] | None = None,
    stdout: TextIO | None = None,
    stderr: TextIO | None = None,
) -> int:
    """Run the command line; returns the exit code (0 ok, 2 user error)."""
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    parser = _build_parser(out, err)
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        if args.command == "identify":
            _identify(args, out)
    except CalibError as exc:
        err.write(f"error: {' '.join(str(exc).split())}\n")
        return 2
    return 0
