"""python -m mjcf export --out DIR [--design FILE] [--gravity] [--timestep S]

FILE is a geometry JSON of any architecture (UPS, PUS, RSS: calib.files.chain_json).

Writes DIR/hexapod.xml and DIR/scene.xml (DIR is created if missing), both or neither.
A bad option or design is one `error:` line naming the option or the file and field,
exit code 2. `main` pins the BLAS thread pools first (calib.threads), as every entry
point does.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from calib.arguments import UniqueOptionsParser
from calib.errors import CalibError, InputError
from calib.files.chain_json import read_chain_design
from calib.files.textfile import exists
from calib.mechanism.design import Design, default_design
from calib.threads import pin_blas_threads
from mjcf.chain_export import chain_export_texts
from mjcf.export import MODEL_FILE, SCENE_FILE, check_output_folder, export_texts, write_texts
from mjcf.options import MIN_TIMESTEP, ModelOptions, check_timestep, max_timestep


def _export(args: argparse.Namespace) -> list[Path]:
    # Options and paths first (both files): a bad one costs no design read or build and
    # writes nothing; the errors name --out.
    check_timestep("--timestep", args.timestep)
    out = check_output_folder(args.out, "--out")
    options = ModelOptions(args.gravity, args.timestep)
    if args.design is None:
        return write_texts(out, export_texts(default_design(), options), "--out")
    source = Path(args.design)
    for name in (MODEL_FILE, SCENE_FILE):
        if exists(source) and (out / name).exists() and source.samefile(out / name):
            raise InputError(f"--out {args.out}: would overwrite the design {source}")
    design = read_chain_design(source)
    try:
        if isinstance(design, Design):
            texts = export_texts(design, options)
        else:
            texts = chain_export_texts(design, options)
    except CalibError as exc:
        # The design was read fine but cannot be built: say which file the fields are in.
        raise type(exc)(f"{source}: {exc}") from None
    return write_texts(out, texts, "--out")


def main(argv: list[str] | None = None) -> int:
    # numpy (mjcf's only BLAS user) is loaded by the imports above, so the limit reaches it.
    pin_blas_threads()
    parser = UniqueOptionsParser(prog="python -m mjcf", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=UniqueOptionsParser)
    exp = sub.add_parser("export", help="write hexapod.xml and scene.xml")
    exp.add_argument("--out", required=True, help="output folder (created if missing)")
    exp.add_argument("--design", help="geometry JSON (default: the reference design)")
    exp.add_argument("--gravity", action="store_true", help="gravity on (default off)")
    exp.add_argument(
        "--timestep",
        type=float,
        default=ModelOptions().timestep,
        help=f"[s], {MIN_TIMESTEP:g} to {max_timestep():.3g} (above, the loop closures turn soft)",
    )
    args = parser.parse_args(argv)
    try:
        for path in _export(args):
            sys.stdout.write(f"{path}\n")
    except CalibError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
