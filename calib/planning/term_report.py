"""Text reports of a plan's non-geometric terms: what is covered, the term stds, and what
the user must do on the machine for the planned directions and payloads to hold.

Units: um for backlash h_i, um/kN for compliance c_i (the deflection per kN of leg force).
"""

from __future__ import annotations

import math

import numpy as np

from calib.planning.term_plan import PlannedTerms
from calib.planning.terms import TermFigures, TermPlanOptions

_UNITS: dict[str, tuple[str, float]] = {
    "backlash": ("backlash h std rms [um]", 1e6),
    "compliance": ("compliance c std rms [um/kN]", 1e9),
}
_WIDTH = 30


def terms_header(options: TermPlanOptions) -> str:
    """What the plan covers: the terms, the load and payload levels; thermal's absence."""
    parts = [f"terms planned for: {', '.join(options.terms)}"]
    load = options.settings.load
    if "compliance" in options.terms and load is not None:
        com = ", ".join(f"{v:g}" for v in load.com)
        parts.append(f"load {load.mass:g} kg at [{com}] m (platform frame)")
        if options.payload_levels:
            levels = ", ".join(f"{v:g}" for v in options.payload_levels)
            parts.append(f"payload levels {levels} of it (the plan's mass column)")
    return (
        "; ".join(parts) + "; thermal not planned (a campaign's temperatures are not "
        "known in advance: record temp through a warm-up)"
    )


def _cell(value: float, scale: float) -> str:
    if not math.isfinite(value):
        return "singular".rjust(_WIDTH)
    return f"{value * scale:.4g}".rjust(_WIDTH)


def term_table(rows: list[tuple[int, str, TermFigures]]) -> str:
    """Rows (poses, label, term figures): each term's rms coefficient std."""
    terms = [t for t, _ in rows[0][2].rms_std]
    width = max([len("set")] + [len(r[1]) for r in rows])
    head = "poses  " + "set".ljust(width) + "".join(_UNITS[t][0].rjust(_WIDTH) for t in terms)
    lines = [head]
    for k, (poses, label, fig) in enumerate(rows):
        if k and poses != rows[k - 1][0]:
            lines.append("")
        cells = "".join(_cell(v, _UNITS[t][1]) for t, v in fig.rms_std)
        lines.append(f"{poses:5d}  {label.ljust(width)}{cells}")
    return "\n".join(lines)


def term_rows(size: int, label: str, part: PlannedTerms) -> list[tuple[int, str, TermFigures]]:
    """The term table rows of one plan beside its random comparison."""
    return [
        (size, label, part.figures),
        (size, "random median", part.random_median),
        (size, "random best 5 %", part.random_best5),
    ]


def realisation_text(size: int, part: PlannedTerms) -> str:
    """The directions and payloads planned, and what the machine must do to give them."""
    lines = []
    o = part.options
    if part.directions is not None and part.ordering is not None:
        d = part.directions
        counts = ", ".join(
            f"leg {i + 1} {int(np.sum(d[:, i] > 0))}/{int(np.sum(d[:, i] < 0))}"
            for i in range(d.shape[1])
        )
        lines.append(f"{size} poses, approach directions outward/inward: {counts}")
        lines.append(
            "  to realise dir1..dir6: move the machine from row to row in file order, every "
            "leg straight to its command (the first row from home; no return home, no "
            "overshoot between rows); after a stop elsewhere (a payload change), go back to "
            "the previous row's pose first. Record the directions the legs really came from "
            "in the measurement CSV's dir1..dir6."
        )
        short = part.ordering.short_moves
        total = d.size
        if short:
            lines.append(
                f"warning: {short} of {total} leg moves between rows are shorter than "
                f"{o.min_move * 1e3:g} mm (--min-move): the lost motion may not be taken up "
                "there; approach those legs with an overshoot of more than the backlash"
            )
        else:
            lines.append(f"  every leg moves at least {o.min_move * 1e3:g} mm between rows")
    if part.mass is not None:
        changes = int(np.sum(np.diff(part.mass) != 0))
        used, rows_at = np.unique(part.mass, return_counts=True)
        levels = ", ".join(f"{m:g} kg ({c} rows)" for m, c in zip(used, rows_at, strict=True))
        lines.append(
            f"  payload: set the payload to the row's mass column [kg] before measuring it "
            f"(rows grouped by level, {changes} change(s)); levels used: {levels}"
        )
    return "\n".join(lines)


def term_metadata(part: PlannedTerms) -> dict[str, object]:
    """The plan sidecar's "terms" entry."""
    o = part.options
    out: dict[str, object] = {
        "terms": list(o.terms),
        "payload_levels": list(o.payload_levels),
        "min_move": o.min_move,
        "figures": part.figures.to_dict(),
        "random_median": part.random_median.to_dict(),
        "random_best5": part.random_best5.to_dict(),
    }
    if part.ordering is not None:
        out["short_moves"] = part.ordering.short_moves
        out["one_sided_legs"] = list(part.ordering.one_sided)
    return out
