"""Later campaigns on the command line: `calib register` and `calib validate`.

A thin layer over calib.api_later (`register`, `validate`): read the files, call, write
the result atomically and print. Warnings are `warning: ...` lines on `err` and a
"warnings" list in the JSON; the exit code stays 0.
"""

from __future__ import annotations

import argparse
import sys
from typing import TextIO

from calib.api import read_design, read_measurements, read_result
from calib.api_later import register, validate
from calib.api_types import Noise
from calib.cli.outputs import check_outputs
from calib.warning_records import print_warnings


def _noise(args: argparse.Namespace) -> Noise:
    return Noise(args.noise_pos, args.noise_rot, args.noise_enc)


def _print_notes(err: TextIO, notes: tuple[str, ...]) -> None:
    for note in notes:
        err.write(f"note: {note}\n")


def register_campaign(args: argparse.Namespace, out: TextIO, err: TextIO | None = None) -> None:
    check_outputs(args.out, [args.geometry, args.measurements])
    result = read_result(args.geometry)
    again = register(result, read_measurements(args.measurements), _noise(args))
    _print_notes(sys.stderr if err is None else err, again.notes)
    again.to_json(args.out)
    out.write(f"{again.summary}\nwrote {args.out}\n")
    print_warnings(sys.stderr if err is None else err, again.warnings)


def validate_campaign(args: argparse.Namespace, out: TextIO, err: TextIO | None = None) -> None:
    inputs = [args.geometry, args.measurements] + ([args.nominal] if args.nominal else [])
    if args.out is not None:
        check_outputs(args.out, inputs)
    result = read_result(args.geometry)
    held = read_measurements(args.measurements)
    nominal = read_design(args.nominal) if args.nominal else None
    report = validate(result, held, nominal, args.frame, _noise(args))
    _print_notes(sys.stderr if err is None else err, report.notes)
    out.write(report.summary + "\n")
    if args.out is not None:
        report.to_json(args.out)
        out.write(f"wrote {args.out}\n")
    print_warnings(sys.stderr if err is None else err, report.warnings)
