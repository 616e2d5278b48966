"""Command line of the bench.

    python -m bench run [--seed S] [--poses N] [--validation M] [--noise-pos SIGMA]
                        [--noise-rot SIGMA] [--gravity | --no-gravity] [--model 36|42|48]
                        [--frame base|tracker] [--tracker pose|points] [--targets M]
                        [--noise-dist COEF] [--target-error SIGMA] [--joint-error SIGMA]
                        [--offset-error SIGMA] [--scale-error SIGMA] [--method NAME]
                        [--save recordings/NAME.rrd] [--summary FILE.json]
                        [--plan PLAN.csv | --plan-poses K]
    python -m bench measure --architecture pus|rss --out NAME.csv [--poses N] [--seed S] ...
    python -m bench report --nominal N.json --result R.json --measurements CAL.csv
                           [--held-out H.csv ...] --save report.rrd

Subcommands register themselves in `SUBCOMMANDS` (name -> (add_arguments, handler)), so
another experiment is added with one entry. User errors print `error: <message>` on one
line to stderr and exit with code 2, and no output file is written. `main` pins the BLAS
thread pools first (bench.common.threads).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TextIO

from bench.common.threads import pin_threads
from calib.arguments import Handler, StreamParser, run_cli

AddArguments = Callable[[argparse.ArgumentParser], None]


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    from bench.run.cli import add_arguments

    add_arguments(parser)


def _handle_run(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.run.cli import handle

    return handle(args, out, err)


def _add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    from bench.sweep.cli import add_arguments

    add_arguments(parser)


def _handle_sweep(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.sweep.cli import run

    return run(args, out, err)


def _add_report_arguments(parser: argparse.ArgumentParser) -> None:
    from bench.report.cli import add_arguments

    add_arguments(parser)


def _handle_report(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.report.cli import handle

    return handle(args, out, err)


def _add_measure_arguments(parser: argparse.ArgumentParser) -> None:
    from bench.measure.cli import add_arguments

    add_arguments(parser)


def _handle_measure(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.measure.cli import handle

    return handle(args, out, err)


SUBCOMMANDS: dict[str, tuple[str, AddArguments, Handler]] = {
    "run": (
        "one calibration experiment: measure, identify, validate, record",
        _add_run_arguments,
        _handle_run,
    ),
    "sweep": (
        "Monte Carlo noise sweep: the paper's method and the efficient estimator against "
        "the Cramer-Rao bound",
        _add_sweep_arguments,
        _handle_sweep,
    ),
    "report": (
        "a calibration's Rerun report from its files (nominal, result, measurements, "
        "held-out campaigns): residuals before/after, outliers, held-out validation, "
        "parameter std, accuracy map",
        _add_report_arguments,
        _handle_report,
    ),
    "measure": (
        "a PUS or RSS machine's measuring campaign: measurement CSV, nominal and truth JSON",
        _add_measure_arguments,
        _handle_measure,
    ),
}


def build_parser(out: TextIO, err: TextIO) -> argparse.ArgumentParser:
    """The parser with one subparser per entry of SUBCOMMANDS."""
    parser = StreamParser(
        prog="python -m bench", description=__doc__.splitlines()[0], out=out, err=err
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=StreamParser)
    for name, (help_text, add_arguments, _) in SUBCOMMANDS.items():
        add_arguments(sub.add_parser(name, help=help_text, description=help_text, out=out, err=err))
    return parser


def _dispatch(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    return SUBCOMMANDS[args.command][2](args, out, err)


def main(
    argv: Sequence[str] | None = None,
    stdout: TextIO | None = None,
    stderr: TextIO | None = None,
) -> int:
    """Run the command line; returns the exit code (0 ok, 2 user error)."""
    pin_threads()
    return run_cli(build_parser, _dispatch, argv, stdout, stderr)
