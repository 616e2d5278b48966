"""Command line of the calibration package.

    python -m calib identify --nominal N.json --measurements M.csv --out R.json
                             [--model 36|42] [--method gls|gls-robust|paper]
                             [--noise-pos M] [--noise-rot RAD] [--noise-enc M]

User errors print `error: <message>` on one line to stderr and exit with code 2;
no output file is written then (results are written atomically, last).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn, TextIO, cast

from calib.errors import CalibError
from calib.geometry import Model
from calib.geometry_io import read_design
from calib.measurements import metadata_path, read_csv
from calib.methods import ASSUMED_NOISE, DEFAULT_METHOD, METHODS
from calib.procedure import identify_measurements, resolve_noise
from calib.result import write_result


class StreamParser(argparse.ArgumentParser):
    """argparse that writes to injected streams; a usage error is one line and exit code 2."""

    def __init__(self, *args: object, out: TextIO, err: TextIO, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._out, self._err = out, err

    def _print_message(self, message: str, file: object = None) -> None:
        if message:
            (self._err if file is sys.stderr else self._out).write(message)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def whole_number(text: str, minimum: int = 0) -> int:
    """argparse type: a whole number >= `minimum` (0: a seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1 (a count)."""
    return whole_number(text, 1)


def sigma(text: str) -> float:
    """argparse type: a finite number >= 0 (a noise standard deviation)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value >= 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _build_parser(out: TextIO, err: TextIO) -> argparse.ArgumentParser:
    parser = StreamParser(
        prog="python -m calib", description=__doc__.splitlines()[0], out=out, err=err
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=StreamParser)
    ident = sub.add_parser(
        "identify",
        help="identify the geometric parameters from measurements",
        out=out,
        err=err,
    )
    ident.add_argument("--nominal", required=True, help="nominal geometry JSON")
    ident.add_argument("--measurements", required=True, help="measurement CSV")
    ident.add_argument("--out", required=True, help="result JSON to write")
    ident.add_argument(
        "--model",
        type=int,
        choices=(36, 42),
        default=36,
        help="36: the joint centres a_i, b_i; 42: also the leg offsets L0_i (default 36)",
    )
    ident.add_argument(
        "--method",
        choices=sorted(METHODS),
        default=DEFAULT_METHOD,
        help=f"estimator (default {DEFAULT_METHOD}: efficient GLS; paper: the paper's per-chain"
        " iterative least squares; gls-robust: GLS that rejects outlier poses)",
    )
    noise = ident.add_argument_group(
        "noise to weight by (each defaults to the measurement metadata, else to an assumed"
        f" tracker: {ASSUMED_NOISE.describe()})"
    )
    noise.add_argument("--noise-pos", type=sigma, metavar="M", help="tracker position sigma [m]")
    noise.add_argument(
        "--noise-rot", type=sigma, metavar="RAD", help="tracker orientation sigma [rad]"
    )
    noise.add_argument("--noise-enc", type=sigma, metavar="M", help="encoder sigma [m]")
    return parser


def _identify(args: argparse.Namespace, out: TextIO) -> None:
    nominal = read_design(args.nominal)
    measurements = read_csv(args.measurements)
    source = str(args.measurements)
    noise = resolve_noise(
        measurements, str(metadata_path(source)), args.noise_pos, args.noise_rot, args.noise_enc
    )
    result = identify_measurements(
        nominal, measurements, cast(Model, args.model), args.method, noise, source
    )
    write_result(result, args.out)
    if args.method != "paper":
        out.write(f"{noise.origin}\n")
    if result.outliers:
        rows = ", ".join(str(k + 1) for k in result.outliers)
        out.write(f"outlier poses rejected (data rows, 1 = first after the header): {rows}\n")
    out.write(f"{result.describe()}\nwrote {args.out}\n")


Handler = Callable[[argparse.Namespace, TextIO, TextIO], int]


def run_cli(
    build_parser: Callable[[TextIO, TextIO], argparse.ArgumentParser],
    handle: Handler,
    argv: Sequence[str] | None,
    stdout: TextIO | None,
    stderr: TextIO | None,
) -> int:
    """Parse, handle, and turn a CalibError into one `error: ...` line and exit code 2.

    Shared by the project's command lines (calib, bench); streams default to sys's.
    """
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    parser = build_parser(out, err)
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        return handle(args, out, err)
    except CalibError as exc:
        err.write(f"error: {' '.join(str(exc).split())}\n")
        return 2


def _handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    if args.command == "identify":
        _identify(args, out)
    return 0


def main(
    argv: Sequence[str] | None = None,
    stdout: TextIO | None = None,
    stderr: TextIO | None = None,
) -> int:
    """Run the command line; returns the exit code (0 ok, 2 user error)."""
    return run_cli(_build_parser, _handle, argv, stdout, stderr)
