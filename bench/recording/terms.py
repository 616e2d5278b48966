"""The non-geometric terms in a run's recording, in their own tab: each leg's residual
against the terms' covariates (temperature, approach direction, leg force), before
(nominal geometry, no term) and after calibration (the result, its terms applied), and
the identified coefficients per leg beside the hidden ones.

A term the residuals follow shows as a slope per leg before calibration (thermal: the
residual grows with the temperature; backlash: it jumps between d = -1 and +1; compliance:
it follows the leg force) and as a flat band after it when the term is modelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun.blueprint as rrb
from numpy.typing import NDArray

from bench.recording.analysis import AnalysisContent, leg_residual_chart
from bench.recording.blueprint import CHARTS
from bench.recording.chart import Axis, Chart, Series
from calib.mechanism.design import N_LEGS

Array = NDArray[np.float64]
TERMS_TAB = "non-geometric terms"
# Per term: the covariate's axis title and scale to it, the coefficient's display scale
# and unit, and what the slope is.
_STYLE: dict[str, tuple[str, float, float, str]] = {
    "thermal": ("leg temperature T [°C]", 1.0, 1e6, "µm/K"),
    "backlash": ("approach direction d [-]", 1.0, 1e6, "µm"),
    "compliance": ("leg force f [N]", 1.0, 1e9, "µm/kN"),
}
_HIDDEN, _FOUND = (120, 120, 120), (30, 100, 220)


@dataclass(frozen=True, eq=False)
class TermView:
    """One term's content: its covariate per pose and leg (n, 6) [deg C, -, N], the hidden
    and identified coefficients (6,) [SI] (None: not known, not modelled)."""

    term: str
    covariate: Array
    hidden: Array | None
    identified: Array | None


def coefficient_chart(view: TermView) -> Chart:
    """The coefficients per leg, hidden and identified, in display units."""
    _, _, scale, unit = _STYLE[view.term]
    legs = np.arange(1, N_LEGS + 1, dtype=float)
    series = []
    for name, values, color, size in (
        ("hidden", view.hidden, _HIDDEN, 4.5),
        ("identified", view.identified, _FOUND, 3.0),
    ):
        if values is not None:
            series.append(Series(name, legs, values * scale, color, line=False, marker=size))
    shown = np.concatenate([np.asarray(s.y, dtype=float) for s in series])
    return Chart(
        Axis("leg", 0.5, N_LEGS + 0.5),
        Axis.fit(unit, shown, zero=True),
        series,
        caption="identified: --terms; not drawn when not modelled",
    )


def log_terms(rec: AnalysisContent, views: Sequence[TermView], before: Array, after: Array) -> None:
    """Charts per term of the residuals (n, 6) [m] before and after against its covariate,
    and of its coefficients; shown together in the TERMS_TAB tab."""
    shown: list[rrb.View] = []
    for view in views:
        title, scale, _, unit = _STYLE[view.term]
        label = title.split(" [")[0]
        for when, r in (("before", before), ("after", after)):
            name = f"terms_{view.term}_{when}"
            caption = f"lines: fit per leg; slope = the {view.term} coefficient"
            chart = leg_residual_chart(view.covariate, r, against=(title, scale, caption))
            heading = f"leg residual {when} [µm] vs {label}"
            rec.log_chart(name, heading, chart)
            shown.append(chart.view(f"/{CHARTS}/{name}", heading))
        if view.hidden is not None or view.identified is not None:
            name = f"terms_{view.term}_coefficients"
            chart = coefficient_chart(view)
            heading = f"{view.term} per leg [{unit}]: hidden, identified"
            rec.log_chart(name, heading, chart)
            shown.append(chart.view(f"/{CHARTS}/{name}", heading))
    if shown:
        rec.layout.extra_tabs.append(rrb.Grid(*shown, name=TERMS_TAB))
