"""`python -m bench measure`: a PUS or RSS machine's measuring campaign written to files.

    python -m bench measure --architecture pus|rss --out NAME.csv [--design FILE]
        [--poses N] [--seed S] [--noise-pos SIGMA] [--noise-rot SIGMA] [--noise-enc SIGMA]
        [--joint-error SIGMA] [--direction-error SIGMA] [--length-error SIGMA]
        [--angle-error SIGMA] [--scale-error SIGMA]

`python -m calib identify --nominal NAME.nominal.json --measurements NAME.csv --model
54|60|66` identifies the machine from these files (bench.measure.campaign); `bench run
--architecture pus|rss` does the whole experiment. User errors raise InputError, which bench.cli
prints in one line (exit 2); nothing is written then.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from bench.common.outputs import Output, check_outputs
from bench.measure.campaign import MeasurePaths, measure, write_campaign_files
from bench.sim.chain_real import ChainErrors, ChainPlatform
from bench.sim.sensors import EncoderModel, TrackerModel
from calib.arguments import positive_int, sigma, whole_number
from calib.errors import InputError
from calib.files.chain_json import read_chain_design
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import PusDesign, default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import RssDesign, rss_design
from calib.observations.poses import metadata_path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `bench measure` (registered in bench.cli SUBCOMMANDS)."""
    d = ChainErrors()
    parser.add_argument("--architecture", required=True, choices=("pus", "rss"))
    parser.add_argument("--out", required=True, help="the measurement CSV (files beside it)")
    parser.add_argument("--design", help="nominal geometry JSON of that architecture")
    parser.add_argument("--poses", type=positive_int, default=60, metavar="N")
    parser.add_argument("--seed", type=whole_number, default=0, metavar="S")
    for option, default, what in (
        ("--noise-pos", 10e-6, "tracker position noise per axis [m]"),
        ("--noise-rot", 50e-6, "tracker orientation noise per axis [rad]"),
        ("--noise-enc", 0.0, "encoder noise [m for PUS, rad for RSS]"),
        ("--joint-error", d.joint_sigma, "hidden error of each joint coordinate [m]"),
        ("--direction-error", d.direction_sigma, "of each rail direction or motor axis [rad]"),
        ("--length-error", d.length_sigma, "of each rod and crank length [m]"),
        ("--angle-error", d.angle_sigma, "of each crank offset [rad]"),
        ("--scale-error", d.scale_sigma, "of each PUS drive scale [-]"),
    ):
        parser.add_argument(option, type=sigma, default=default, metavar="SIGMA", help=what)


def _nominal(args: argparse.Namespace) -> PusChains | RssChains:
    """The nominal chains: the reference machine or --design, checked to be of the kind."""
    kind = str(args.architecture).upper()
    if args.design is None:
        return PusChains(default_pus_design(), 60) if kind == "PUS" else RssChains(rss_design())
    design = read_chain_design(args.design)
    if kind == "PUS" and isinstance(design, PusDesign):
        return PusChains(design, 60)
    if kind == "RSS" and isinstance(design, RssDesign):
        return RssChains(design)
    raise InputError(f"--design {args.design}: is not a {kind} geometry (--architecture {kind})")


def handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    """Measure and write; prints the files written."""
    paths = MeasurePaths.beside(Path(args.out))
    outputs = [
        Output("--out", paths.measurements),
        Output("--out", metadata_path(paths.measurements)),
        Output("--out", paths.nominal),
        Output("--out", paths.truth),
    ]
    check_outputs(outputs, [] if args.design is None else [args.design])
    nominal = _nominal(args)
    errors = ChainErrors(
        args.joint_error, args.direction_error, args.length_error, args.angle_error,
        args.scale_error,
    )  # fmt: skip
    platform = ChainPlatform.from_seed(nominal, args.seed, errors)
    tracker = TrackerModel(position_sigma=args.noise_pos, orientation_sigma=args.noise_rot)
    m = measure(platform, args.poses, args.seed, tracker, EncoderModel(noise_sigma=args.noise_enc))
    write_campaign_files(paths, m, platform)
    for item in outputs:
        out.write(f"{item.path}\n")
    return 0
