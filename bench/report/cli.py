"""`python -m bench report`: a calibration's Rerun report, from its files alone.

    python -m bench report --nominal N.json --result R.json --measurements CAL.csv
                           [--held-out H.csv ...] --save report.rrd

Any calibration made by `calib identify` (or `bench run`): pose or point CSVs, base or
tracker frame, models 36, 42 and 48. The output is checked before any work and written
atomically at the end; user errors raise InputError, which bench.cli prints in one line
(exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from bench.common.outputs import Output, check_folder, check_outputs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--nominal", required=True, help="nominal geometry JSON")
    parser.add_argument("--result", required=True, help="identification result JSON")
    parser.add_argument(
        "--measurements", required=True, help="the calibration campaign's CSV (pose or point)"
    )
    parser.add_argument(
        "--held-out",
        nargs="+",
        default=[],
        metavar="H.csv",
        help="held-out campaigns (measured like the calibration one), validated before "
        "(nominal) and after (result), the frames re-registered to each geometry",
    )
    parser.add_argument("--save", required=True, metavar="FILE.rrd", help="the recording")


def handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    from bench.report.data import build_report
    from bench.report.record import record_report

    save = Path(args.save)
    inputs = [args.nominal, args.result, args.measurements, *args.held_out]
    folder = save.parent
    new = () if folder.is_dir() else (check_folder(folder, "--save"),)
    check_outputs([Output("--save", save)], inputs, new)
    data = build_report(args.nominal, args.result, args.measurements, list(args.held_out))
    rows = record_report(save, data)
    cal = data.calibration
    out.write(
        f"report of {args.result} (model {data.model}, {data.frame} frame) on "
        f"{len(cal.measurements)} calibration poses"
        + "".join(f", {len(h.measurements)} held-out poses of {h.source}" for h in data.held_out)
        + f": {sum(rows.values())} rows\nwrote {save}\n"
    )
    for h in data.held_out:
        for w in h.warnings:
            err.write(f"warning: {h.source}: {' '.join(w.split())}\n")
    return 0
