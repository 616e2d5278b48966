"""Text reports of pose planning: the figures table, the gains, O1-O5, the weak directions.

Report units: um for lengths, urad for angles, ppm for leg scales; the figures are
defined in calib.planning.figures, the indices in calib.planning.observability.
"""

from __future__ import annotations

import math

from calib.planning.figures import PlanFigures, RandomComparison
from calib.planning.observability import ObservabilityIndices, WeakDirection

_COLUMNS: tuple[tuple[str, str, str, float], ...] = (
    # (field, header line 1, header line 2, report scale)
    ("rms_parameter_std", "param std", "rms [um]", 1e6),
    ("rms_scale_std", "scale std", "rms [ppm]", 1e6),
    ("worst_position_std", "pos std", "worst [um]", 1e6),
    ("rms_position_std", "pos std", "rms [um]", 1e6),
    ("worst_orientation_std", "rot std", "worst [urad]", 1e6),
    ("rms_orientation_std", "rot std", "rms [urad]", 1e6),
)
_WIDTH = 13


def _cell(value: float, scale: float) -> str:
    if math.isinf(value):
        return "singular".rjust(_WIDTH)
    return f"{value * scale:.4g}".rjust(_WIDTH)


def figures_table(rows: list[tuple[int, str, PlanFigures]], scales: bool) -> str:
    """Rows (poses, label, figures) under a two-line header; `scales`: the model-48 column."""
    cols = [c for c in _COLUMNS if scales or c[0] != "rms_scale_std"]
    label_width = max([len("set")] + [len(r[1]) for r in rows])
    head1 = "poses  " + "".ljust(label_width) + "".join(c[1].rjust(_WIDTH) for c in cols)
    head2 = "       " + "set".ljust(label_width) + "".join(c[2].rjust(_WIDTH) for c in cols)
    lines = [head1, head2]
    for k, (poses, label, fig) in enumerate(rows):
        if k and poses != rows[k - 1][0]:
            lines.append("")
        cells = "".join(_cell(getattr(fig, c[0]), c[3]) for c in cols)
        lines.append(f"{poses:5d}  {label.ljust(label_width)}{cells}")
    return "\n".join(lines)


def comparison_rows(
    size: int, label: str, figures: PlanFigures, random: RandomComparison | None
) -> list[tuple[int, str, PlanFigures]]:
    """The table rows of one set beside its random comparison."""
    rows = [(size, label, figures)]
    if random is not None:
        rows.append((size, f"random median ({random.sets} sets)", random.median))
        rows.append((size, "random best 5 %", random.best5))
    return rows


def _ratio(random: float, planned: float) -> str:
    """E.g. '2.5x smaller', or '1.33x larger' when the set is worse than the random median."""
    if not (math.isfinite(random) and math.isfinite(planned) and planned > 0 and random > 0):
        return "n/a"
    if random >= planned:
        return f"{random / planned:.3g}x smaller"
    return f"{planned / random:.3g}x larger"


def gain_line(size: int, figures: PlanFigures, random: RandomComparison, what: str) -> str:
    """How many times smaller (or larger) the set's figures are than the random median's."""
    m = random.median
    return (
        f"{size} poses, {what} against the random median: rms parameter std "
        f"{_ratio(m.rms_parameter_std, figures.rms_parameter_std)}, worst position std "
        f"{_ratio(m.worst_position_std, figures.worst_position_std)}, worst orientation std "
        f"{_ratio(m.worst_orientation_std, figures.worst_orientation_std)}"
    )


_INDEX_ROWS: tuple[tuple[str, str, str], ...] = (
    ("o1", "(s_1 s_2 ... s_m)^(1/m) / sqrt(n)", "Borm & Menq 1991"),
    ("o2", "s_m / s_1", "Driels & Pathre 1990"),
    ("o3", "s_m", "Nahvi, Hollerbach & Hayward 1994"),
    ("o4", "s_m^2 / s_1", "Nahvi & Hollerbach 1996"),
    ("o5", "1 / sum_i 1/s_i^2", "Sun & Hollerbach 2008"),
)


def observability_text(obs: ObservabilityIndices) -> str:
    """O1-O5 with their formulas and sources, and the condition number."""
    lines = [
        f"observability of the whitened identification Jacobian ({obs.rows} x "
        f"{obs.parameters}; singular values s_1 >= ... >= s_m, 1/m; n = {obs.poses} poses; "
        "larger is better):"
    ]
    for name, formula, source in _INDEX_ROWS:
        value = getattr(obs, name)
        lines.append(f"  {name.upper()} = {value:<11.4g} {formula:<36} {source}")
    lines.append(f"  condition number s_1 / s_m = {obs.condition_number:.4g}")
    return "\n".join(lines)


def directions_text(directions: tuple[WeakDirection, ...]) -> str:
    """The weakest directions, largest std first (coefficients relative to the largest)."""
    lines = [
        "weakest parameter directions (std of the unit-vector combination; coefficients "
        "relative to the largest):"
    ]
    for k, d in enumerate(directions, start=1):
        lines.append(f"  {k}. {d.std * 1e6:9.4g} um  {d.description}")
    return "\n".join(lines)
