"""`python -m calib plan`: plan calibration poses, or evaluate an existing pose set.

    python -m calib plan --nominal N.json --poses 30 --out plan.csv
    python -m calib plan --nominal N.json --poses 12,24,48,96 --out plan.csv   # how many
    python -m calib plan --nominal N.json --evaluate cal.csv

calib.cli.main wires it in with `add_plan_parser(sub, out, err)` (calib.cli.plan_args,
re-exported here) and `run_plan(args, out)`; `main` runs it alone (the same parser and
error handling, for tests). calib.cli.main is imported inside the functions: it imports
this module.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from calib.arguments import StreamParser, run_cli
from calib.cli.outputs import check_not_sidecar
from calib.cli.plan_args import DEFAULT_ROTATION, TRANSLATION_OF_STROKE, add_plan_parser
from calib.cli.plan_terms import (
    plan_covariates,
    term_options,
    write_evaluated_terms,
    write_terms,
)
from calib.errors import InputError
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.point_procedure import ASSUMED_POINT_NOISE
from calib.files.atomic import check_output_path
from calib.files.chain_json import chain_design_from_dict
from calib.files.design_json import read_targets
from calib.files.plan_csv import METADATA_KEY, read_pose_set, write_plan
from calib.files.textfile import read_json
from calib.mechanism.chains.kinds import ACTUATOR_UNITS
from calib.mechanism.design import Design
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.observations.poses import metadata_path
from calib.planning.candidates import (
    DEFAULT_MAX_CONDITION,
    DEFAULT_STROKE_MARGIN,
    CandidateLimits,
    Machine,
    PoseBox,
    machine_geometry,
)
from calib.planning.chain_information import chain_translation, plan_machine
from calib.planning.exchange import Criterion, ExchangeOptions
from calib.planning.poses import (
    Plan,
    PlanContext,
    PlanOptions,
    check_plan_size,
    evaluate_poses,
    plan_poses,
    planning_context,
)
from calib.planning.report import (
    comparison_rows,
    directions_text,
    figures_table,
    gain_line,
    observability_text,
)
from calib.planning.term_report import term_metadata, terms_header
from calib.planning.terms import TermPlanOptions

__all__ = [
    "add_plan_parser", "main", "out_paths", "plan_covariates", "plan_metadata", "plan_noise",
    "plan_options",
    "run_plan",
]  # fmt: skip


def _noise(args: argparse.Namespace) -> PoseNoise | PointNoise:
    return plan_noise(args.tracker, args.noise_pos, args.noise_rot, args.noise_enc)


def plan_noise(
    tracker: str, position: float | None, rotation: float | None, encoder: float | None
) -> PoseNoise | PointNoise:
    """The sigmas given (None: not given) over the assumed tracker (calib.estimation.methods,
    calib.estimation.point_procedure) of a "pose" or "points" tracker."""
    if tracker == "points":
        if rotation is not None:
            raise InputError(
                "--noise-rot: does not apply to a point tracker (a reflector has no "
                "orientation); give --noise-pos (per coordinate) and --noise-enc"
            )
        b = ASSUMED_POINT_NOISE
        return PointNoise(
            b.sigma_point if position is None else position,
            b.distance_coefficient,
            b.sigma_encoder if encoder is None else encoder,
        )
    a = ASSUMED_NOISE
    return PoseNoise(
        a.sigma_position if position is None else position,
        a.sigma_rotation if rotation is None else rotation,
        a.sigma_encoder if encoder is None else encoder,
    )


def _targets(args: argparse.Namespace, design: Machine) -> list[list[float]] | None:
    if args.tracker != "points" or not isinstance(design, Design):  # chains: pose trackers
        return None
    targets = read_targets(args.nominal)
    if targets is None:
        raise InputError(
            f"{args.nominal}: no field targets: a point tracker needs the nominal target "
            "positions (platform frame, m)"
        )
    return targets


def _options(
    args: argparse.Namespace, design: Machine, noise: PoseNoise | PointNoise
) -> PlanOptions:
    return plan_options(
        design, args.nominal, noise, translation=args.translation, rotation=args.rotation,
        stroke_margin=args.stroke_margin, max_condition=args.max_condition,
        model=args.model, frame=args.frame, tracker=args.tracker,
        criterion=args.criterion, candidates=args.candidates, validation=args.validation,
        random_sets=args.random_sets, restarts=args.restarts, seed=args.seed,
        terms=term_options(args),
    )  # fmt: skip


def plan_options(
    design: Machine,
    source: str,
    noise: PoseNoise | PointNoise,
    *,
    translation: float | None = None,
    rotation: float = DEFAULT_ROTATION,
    stroke_margin: float = DEFAULT_STROKE_MARGIN,
    max_condition: float = DEFAULT_MAX_CONDITION,
    model: int = 36,
    frame: str = "base",
    tracker: str = "pose",
    criterion: Criterion = "d",
    candidates: int = PlanOptions.candidates,
    validation: int = PlanOptions.validation,
    random_sets: int = PlanOptions.random_sets,
    restarts: int = ExchangeOptions.restarts,
    seed: int = 0,
    terms: TermPlanOptions | None = None,
) -> PlanOptions:
    """The options of `calib plan` (its defaults; `translation` None: TRANSLATION_OF_STROKE
    of the stroke of a UPS `design`, read from `source`, a chain set's
    calib.planning.chain_information.chain_translation; `terms`: calib.planning.terms)."""
    if translation is None and not isinstance(design, Design):
        translation = chain_translation(design)
    if translation is None:
        if design.stroke is None:
            raise InputError(f"{source}: no stroke; give the box with --translation")
        translation = TRANSLATION_OF_STROKE * (design.stroke[1] - design.stroke[0])
    return PlanOptions(
        box=PoseBox(translation, rotation),
        limits=CandidateLimits(stroke_margin, max_condition),
        noise=noise,
        model=model,
        frame=frame,
        tracker=tracker,
        criterion=criterion,
        candidates=candidates,
        validation=validation,
        random_sets=random_sets,
        exchange=ExchangeOptions(restarts=restarts),
        seed=seed,
        terms=TermPlanOptions() if terms is None else terms,
    )


def _check_arguments(args: argparse.Namespace) -> None:
    if (args.poses is None) == (args.evaluate is None):
        raise InputError("give either --poses K (plan) or --evaluate POSES.csv, not both or none")
    if args.poses is not None and args.out is None:
        raise InputError("--poses: needs --out PLAN.csv")
    if args.evaluate is not None and args.out is not None:
        raise InputError("--out: --evaluate writes no file; drop --out")
    if args.poses_frame == "tracker" and (args.evaluate is None or args.frame != "tracker"):
        raise InputError("--poses-frame tracker: only with --evaluate and --frame tracker")
    if args.terms and args.tracker == "points":
        raise InputError("--terms: a pose tracker only (point data do not take terms yet)")


def _header(args: argparse.Namespace, context: PlanContext) -> str:
    o = context.options
    p_h = np.round(context.home[0] * 1e3, 6) + 0.0  # [mm]; + 0.0 turns -0 into 0
    n, uniform = len(context.candidates.poses), context.candidates.uniform
    targets = context.space.targets
    tracker = "pose tracker" if targets is None else f"point tracker ({len(targets)} targets)"
    machine = context.space.design
    arch = "" if isinstance(machine, Design) else machine.architecture
    kind = f"{arch} (q in {ACTUATOR_UNITS[arch]}), " if arch else ""
    return "\n".join(
        [
            f"nominal {args.nominal}; {kind}model {o.model}, frame {o.frame}, {tracker}, "
            f"criterion {o.criterion.upper()}, seed {o.seed}",
            f"box about home (x {p_h[0]:.4g}, y {p_h[1]:.4g}, z {p_h[2]:.4g} mm): "
            f"{o.box.describe()}; {o.limits.describe()}",
            f"noise: {o.noise.describe()}",
            f"{n} candidates ({uniform} uniform in the box, {n - uniform} on its faces); "
            f"{o.validation} validation poses; {o.random_sets} random sets per size",
        ]
    )


def out_paths(out: str, sizes: Sequence[int]) -> list[Path]:
    """The plan CSV of each size: `out` itself for one size, else `STEM.K<size>.csv`."""
    base = Path(out)
    if len(sizes) == 1:
        return [base]
    return [base.with_name(f"{base.stem}.K{k}{base.suffix}") for k in sizes]


def plan_metadata(context: PlanContext, plan: Plan) -> dict[str, Any]:
    """The plan sidecar's content (options, exchange trace, figures) of `plan`."""
    o = context.options
    machine = context.space.design
    kind = {} if isinstance(machine, Design) else {"architecture": machine.architecture}
    return {
        **kind,
        "seed": o.seed,
        "poses": plan.size,
        "criterion": o.criterion,
        "model": o.model,
        "frame": o.frame,
        "box": {"translation": o.box.translation, "rotation": o.box.rotation},
        "limits": {
            "stroke_margin": o.limits.stroke_margin,
            "max_condition": o.limits.max_condition,
        },
        "tracker": o.tracker,
        "noise": dataclasses.asdict(o.noise),
        "candidates": len(context.candidates.poses),
        "exchange_criterion": plan.exchange.criterion,
        "trace": [
            {"restart": r.restart, "iteration": r.iteration, "criterion": r.criterion}
            for r in plan.exchange.trace
        ],
        "figures": plan.figures.to_dict(),
        "random_median": plan.random.median.to_dict(),
        "random_best5": plan.random.best5.to_dict(),
        **({} if plan.terms is None else {"terms": term_metadata(plan.terms)}),
    }


def _checked_outputs(args: argparse.Namespace) -> list[Path]:
    """The plan files to write (CSV per size), each checked writable and not the nominal."""
    check_output_path(args.out)  # first: an empty name or a folder has no stem to extend
    check_not_sidecar(args.out)
    paths = out_paths(args.out, args.poses)
    nominal = Path(args.nominal).resolve()
    for path in paths:
        for target in (path, metadata_path(path)):
            check_output_path(target)
            if target.resolve() == nominal:
                raise InputError(f"--out {path}: writes {target}, the --nominal input")
        _check_replaces_a_plan(path)
    return paths


def _check_replaces_a_plan(path: Path) -> None:
    """InputError unless the plan CSV `path` and its sidecar are new or an earlier plan's.

    A plan reads like measurements (the same columns): an existing CSV or sidecar is
    replaced only when the sidecar says it is a plan (its "plan" key), never a
    measurement campaign, which would be lost.
    """
    side = metadata_path(path)
    if not path.exists() and not side.exists():
        return
    try:
        meta = read_json(side) if side.exists() else None
    except InputError:
        meta = None
    if not (isinstance(meta, dict) and METADATA_KEY in meta):
        found = path if path.exists() else side
        raise InputError(
            f"--out {path}: {found} exists and is not a plan (its sidecar {side} is missing "
            f"or has no {METADATA_KEY!r} key): measurements? calib plan replaces only an "
            "earlier plan; choose another name"
        )


def _plan(
    args: argparse.Namespace, design: Machine, context: PlanContext, paths: list[Path], out: TextIO
) -> None:
    sizes: tuple[int, ...] = args.poses
    geometry = machine_geometry(design)
    for k in sizes:
        check_plan_size(context, k)  # every size before the first exchange
    plans = [plan_poses(context, k) for k in sizes]  # all planned before anything is written
    rows = []
    for plan in plans:
        rows += comparison_rows(
            plan.size, f"planned ({args.criterion.upper()})", plan.figures, plan.random
        )
    out.write(_header(args, context) + "\n")
    if context.terms is not None:
        out.write(terms_header(context.options.terms) + "\n")
    for plan in plans:
        ex = plan.exchange
        passes = sum(1 for r in ex.trace if r.restart == ex.best_restart and r.iteration > 0)
        out.write(
            f"exchange, {plan.size} poses: criterion {ex.criterion:.4g} after {passes} passes "
            f"of start {ex.best_restart} of {context.options.exchange.restarts}\n"
        )
    if context.terms is not None:
        out.write("the geometry's figures with the terms identified too:\n")
    out.write(figures_table(rows, bool(context.space.scale_columns.size)) + "\n")
    for plan in plans:
        out.write(gain_line(plan.size, plan.figures, plan.random, "planned") + "\n")
    write_terms(args.criterion, plans, out)
    for plan, path in zip(plans, paths, strict=True):
        meta = plan_metadata(context, plan)
        written = write_plan(path, geometry, plan.poses, meta, plan_covariates(plan))
        out.write(f"wrote {', '.join(str(w) for w in written)} ({plan.size} poses)\n")


def _evaluate(
    args: argparse.Namespace, design: Machine, noise: PoseNoise | PointNoise, out: TextIO
) -> None:
    pose_noise = noise if isinstance(noise, PoseNoise) else None
    source = read_pose_set(args.evaluate, design, args.poses_frame, pose_noise)
    options = _options(args, design, noise)
    context = planning_context(design, options, source.frames, _targets(args, design))
    recorded = (source.encoders, source.covariates)
    ev = evaluate_poses(context, source.poses, str(args.evaluate), args.weakest, recorded)
    out.write(_header(args, context) + "\n")
    out.write(f"evaluate {args.evaluate}: {ev.size} poses ({source.origin})\n")
    if ev.outside_box or ev.infeasible:
        hint = ""
        if ev.outside_box == ev.size and args.poses_frame == "base":
            hint = (
                " (measurements in the tracker's frame? use --frame tracker --poses-frame tracker)"
            )
        out.write(
            f"note: {ev.outside_box} of {ev.size} poses lie outside the box, {ev.infeasible} "
            f"outside the stroke margins or the conditioning limit{hint}\n"
        )
    out.write(
        figures_table(
            comparison_rows(ev.size, "this set", ev.figures, ev.random),
            bool(context.space.scale_columns.size),
        )
        + "\n"
    )
    if ev.random is not None:
        out.write(gain_line(ev.size, ev.figures, ev.random, "this set") + "\n")
    else:
        out.write(f"(no random comparison: {ev.size} poses exceed the uniform candidates)\n")
    write_evaluated_terms(ev, out)
    out.write(observability_text(ev.observability) + "\n")
    out.write(directions_text(ev.weakest) + "\n")


def run_plan(args: argparse.Namespace, out: TextIO) -> None:
    """Handle the parsed `plan` arguments; raises CalibError on bad input (nothing written).
    A PUS or RSS nominal plans its chains by the same calls (calib.planning.poses)."""
    _check_arguments(args)
    paths = _checked_outputs(args) if args.poses is not None else []  # before any work
    geometry = chain_design_from_dict(read_json(args.nominal), str(args.nominal))
    design = plan_machine(geometry, args.model, str(args.nominal))
    args.model = design.model if not isinstance(design, Design) else args.model or 36
    noise = _noise(args)
    if args.evaluate is not None:
        _evaluate(args, design, noise, out)
        return
    targets = _targets(args, design)
    context = planning_context(design, _options(args, design, noise), targets=targets)
    _plan(args, design, context, paths, out)


def _build_parser(out: TextIO, err: TextIO) -> argparse.ArgumentParser:
    parser = StreamParser(prog="python -m calib", out=out, err=err)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=StreamParser)
    add_plan_parser(sub, out, err)
    return parser


def _handle(args: argparse.Namespace, out: TextIO, err: TextIO) -> int:
    run_plan(args, out)
    return 0


def main(
    argv: Sequence[str] | None = None, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """`python -m calib plan ...` on its own (argv includes "plan"); returns the exit code."""
    return run_cli(_build_parser, _handle, argv, stdout, stderr)
