"""Command line of the calibration package.

    python -m calib identify --nominal N.json --measurements M.csv --out R.json
                             [--model 36|42|48] [--method gls|gls-robust|paper]
                             [--frame base|tracker] [--noise estimate]
                             [--noise-pos M] [--noise-rot RAD] [--noise-enc M]
    python -m calib register --geometry R.json --measurements M.csv --out R2.json
    python -m calib validate --geometry R.json --measurements M.csv [--frame tracker]
                             [--nominal N.json] [--out V.json]
    python -m calib plan --nominal N.json --poses K[,K...] --out plan.csv [...]
    python -m calib plan --nominal N.json --evaluate POSES.csv

User errors print `error: <message>` on one line to stderr and exit with code 2;
no output file is written then (results are written atomically, last). Warnings (the
data do not fit the model, a joint far from nominal, ...) print `warning: ...` lines to
stderr; the result is still written and the exit code stays 0.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import TextIO

from calib.api import identify, read_design, read_measurements
from calib.api_types import Data, Noise
from calib.arguments import StreamParser, run_cli, sigma
from calib.cli.later import register_campaign, validate_campaign
from calib.cli.outputs import check_outputs
from calib.cli.plan import add_plan_parser, run_plan
from calib.errors import SidecarError
from calib.estimation.methods import ASSUMED_NOISE, DEFAULT_METHOD, METHODS
from calib.mechanism.design import MODELS
from calib.observations.points import is_point_file
from calib.observations.poses import metadata_path
from calib.threads import pin_blas_threads
from calib.warning_records import print_warnings

# The PUS and RSS models (DESIGN.md "Other architectures").
CHAIN_MODELS = (54, 60, 66)
FRAME_HELP = (
    "frame of the measured poses: base (default: the platform frame in the base frame) or "
    "tracker (a target frame on the platform, in the tracker's own frame: base_in_tracker "
    "and marker_in_platform are identified too, from a closed-form start)"
)


def _noise_options(parser: argparse.ArgumentParser, estimate: bool) -> None:
    noise = parser.add_argument_group(
        "noise to weight by (each defaults to the measurement metadata, else to an assumed"
        f" tracker: {ASSUMED_NOISE.describe()}; assumed noise scales the reported std by the"
        " a-posteriori variance factor)"
    )
    if estimate:
        noise.add_argument(
            "--noise",
            choices=("estimate",),
            help="estimate: the tracker position, orientation and encoder sigmas from the "
            "residuals (REML variance components), reported in the result",
        )
    noise.add_argument("--noise-pos", type=sigma, metavar="M", help="tracker position sigma [m]")
    noise.add_argument(
        "--noise-rot", type=sigma, metavar="RAD", help="tracker orientation sigma [rad]"
    )
    noise.add_argument("--noise-enc", type=sigma, metavar="M", help="encoder sigma [m]")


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
        choices=MODELS + CHAIN_MODELS,
        default=36,
        help="36: the joint centres a_i, b_i; 42: also the leg offsets L0_i; 48: also the "
        "leg scales s_i (L = L0 + s q; drive pitch or encoder factor errors) (default 36); "
        "a PUS nominal: 54 (joints, rail directions, rod lengths) or 60 (and drive scales); "
        "an RSS nominal: 66 (joints, motor axes, crank lengths and offsets, rod lengths)",
    )
    ident.add_argument(
        "--method",
        choices=sorted(METHODS),
        default=DEFAULT_METHOD,
        help=f"estimator (default {DEFAULT_METHOD}: efficient GLS; paper: the paper's per-chain"
        " iterative least squares, in the tracker frame alternated with registration;"
        " gls-robust: GLS that rejects poses standing out from the others, and says"
        " 'model error suspected' instead when the residuals are large everywhere or"
        " follow a leg's displacement)",
    )
    ident.add_argument("--frame", choices=("base", "tracker"), default="base", help=FRAME_HELP)
    ident.add_argument(
        "--terms",
        default="",
        metavar="T[,T...]",
        help="non-geometric terms identified too: thermal (column temp or temp1..temp6), "
        "backlash (dir1..dir6), compliance (the nominal's load or a column mass)",
    )
    _noise_options(ident, estimate=True)
    reg = sub.add_parser(
        "register",
        help="re-register a later campaign's frames with the geometry fixed",
        out=out,
        err=err,
    )
    reg.add_argument("--geometry", required=True, help="identified geometry (result) JSON")
    reg.add_argument("--measurements", required=True, help="the new campaign's CSV")
    reg.add_argument("--out", required=True, help="result JSON with the new frames")
    _noise_options(reg, estimate=False)
    val = sub.add_parser(
        "validate",
        help="held-out leg (PUS, RSS: chain) residuals and pose errors before (nominal) and "
        "after (result)",
        out=out,
        err=err,
    )
    val.add_argument("--geometry", required=True, help="identified geometry (result) JSON")
    val.add_argument("--measurements", required=True, help="held-out measurement CSV")
    val.add_argument("--frame", choices=("base", "tracker"), default="base", help=FRAME_HELP)
    val.add_argument("--nominal", help="nominal geometry JSON (adds the 'before' rows)")
    val.add_argument("--out", help="write the figures as JSON")
    _noise_options(val, estimate=False)
    add_plan_parser(sub, out, err)
    return parser


def command_noise(args: argparse.Namespace) -> Noise:
    """The noise options as calib.Noise (None where not given)."""
    return Noise(
        args.noise_pos, args.noise_rot, args.noise_enc, getattr(args, "noise", None) == "estimate"
    )


def _read_measurements(source: str, noise: Noise, err: TextIO) -> Data:
    """The CSV and its sidecar; a malformed sidecar of pose data only matters when the
    noise is not all given on the command line (it is then the noise's source)."""
    try:
        return read_measurements(source)
    except SidecarError as exc:
        if is_point_file(source) or not noise.complete:
            raise
        side = metadata_path(source)
        err.write(f"warning: ignored {side} ({' '.join(str(exc).split())}): the noise is given\n")
        return read_measurements(source, metadata=False)


def _identify(args: argparse.Namespace, out: TextIO, err: TextIO) -> None:
    check_outputs(args.out, [args.nominal, args.measurements])
    nominal = read_design(args.nominal)
    noise = command_noise(args)
    data = _read_measurements(str(args.measurements), noise, err)
    result = identify(nominal, data, args.model, args.frame, args.method, noise, args.terms)
    result.to_json(args.out)
    out.write(f"{result.summary}\nwrote {args.out}\n")
    print_warnings(err, result.warnings)


def _handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    if args.command == "identify":
        _identify(args, out, err)
    elif args.command == "register":
        register_campaign(args, out, err)
    elif args.command == "validate":
        validate_campaign(args, out, err)
    elif args.command == "plan":
        run_plan(args, out)
    return 0


def main(
    argv: Sequence[str] | None = None,
    stdout: TextIO | None = None,
    stderr: TextIO | None = None,
) -> int:
    """Run the command line; returns the exit code (0 ok, 2 user error)."""
    pin_blas_threads()
    return run_cli(_build_parser, _handle, argv, stdout, stderr)
