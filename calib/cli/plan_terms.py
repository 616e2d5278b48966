"""The non-geometric terms of `python -m calib plan` (calib.planning.terms): the options
read from the arguments and the nominal, the plan CSV's term columns, the term report."""

from __future__ import annotations

import argparse
from typing import TextIO

from calib.errors import InputError
from calib.files.textfile import read_json
from calib.mechanism.terms import Covariates, settings_from_dict
from calib.planning.poses import Evaluation, Plan
from calib.planning.term_report import realisation_text, term_rows, term_table
from calib.planning.terms import TermPlanOptions, term_plan_options


def term_options(args: argparse.Namespace) -> TermPlanOptions:
    """The terms of `--terms`, `--payload-levels`, `--min-move` and the nominal's load."""
    if not args.terms:
        if args.payload_levels:
            raise InputError("--payload-levels: only with --terms compliance")
        return TermPlanOptions()
    content = read_json(args.nominal)
    settings = settings_from_dict(content if isinstance(content, dict) else {}, args.nominal)
    return term_plan_options(args.terms, settings, args.nominal, args.payload_levels, args.min_move)


def plan_covariates(plan: Plan) -> Covariates | None:
    """The plan CSV's term columns: dir1..dir6 (backlash), mass (payload levels)."""
    t = plan.terms
    if t is None or (t.directions is None and t.mass is None):
        return None
    return Covariates(None, t.directions, t.mass)


def write_terms(criterion: str, plans: list[Plan], out: TextIO) -> None:
    """The term table and, per plan, how its directions and payloads are realised."""
    parts = [(plan.size, plan.terms) for plan in plans if plan.terms is not None]
    if not parts:
        return
    label = f"planned ({criterion.upper()})"
    out.write(term_table([r for k, t in parts for r in term_rows(k, label, t)]) + "\n")
    for k, t in parts:
        text = realisation_text(k, t)
        if text:
            out.write(text + "\n")


def write_evaluated_terms(ev: Evaluation, out: TextIO) -> None:
    """An evaluated set's term table and where its approach directions came from."""
    t = ev.terms
    if t is None:
        return
    out.write("(the figures above are the geometry's with the terms identified too)\n")
    rows = [(ev.size, "this set", t.figures)]
    if t.random_median is not None and t.random_best5 is not None:
        rows += [(ev.size, "random median", t.random_median)]
        rows += [(ev.size, "random best 5 %", t.random_best5)]
    out.write(term_table(rows) + "\n")
    if t.directions_from is not None:
        out.write(f"approach directions from {t.directions_from}\n")
