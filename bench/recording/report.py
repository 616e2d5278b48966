"""The `.rrd` of a calibration report (`python -m bench report`): `ReportRecorder`.

A run's Recorder without the truth: the 3D scene holds the nominal and the identified
joints with the change between them as magnified arrows, the identified tracker and
target frames, the platform at every measured pose; the residuals per leg against the
leg displacement before (the nominal) and after (the result), outliers ringed and named
by their file line, and by pose (calibration poses first, then the held-out ones, on the
`pose` timeline); the held-out residual RMS per leg (or reflector) before and after and
the held-out pose errors; the parameters' std and change as bars; the accuracy map of
the identified model; and the report's texts. Its default layout (`report_blueprint`)
is built from the run's pieces (bench.recording.blueprint) and has nothing empty at the
default cursor (bench.recording.readback).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from bench.recording.analysis import leg_residual_chart
from bench.recording.blueprint import (
    CONVERGENCE,
    LEG_RESIDUALS,
    VALIDATION,
    RunLayout,
    _accuracy_views,
    _chart,
    _scene_view,
    _tabs_or_view,
    _texts,
    _validation_scene,
    factor_text,
)
from bench.recording.chart import Axis, Chart, Series
from bench.recording.common import LEG_COLORS, POSE_TIMELINE
from bench.recording.recorder import Recorder
from calib.mechanism.design import Design

Array = NDArray[np.float64]
BEFORE_CHART = "leg_residuals_before"
HELD_OUT_CHART = "held_out_rms"
_BEFORE, _AFTER = (215, 40, 40), (30, 100, 220)


class ReportRecorder(Recorder):
    """Log one calibration report into `path` (module docstring)."""

    def blueprint(self) -> rrb.Blueprint:
        return report_blueprint(self.layout)

    def log_geometry(self, nominal: Design, identified: Design) -> float:
        """The outlines through the identified joints, both designs' joint centres, and
        arrows nominal -> identified magnified (1-2-5; the factor in the 3D view's title).
        Returns the factor."""
        self._outlines(identified)
        self._joint_points({"nominal": nominal, "identified": identified})
        factor = self._joint_arrows(nominal, identified, "joint_errors", "nominal->identified",
                                    None, (220, 30, 30))  # fmt: skip
        self.layout.scene_title = (
            "calibration [m]: joints nominal grey, identified orange; arrows "
            f"{factor_text(factor)} nominal→identified (red)"
        )
        return factor

    def _series(self, entity: str, first: int, values: Array, names: list[str]) -> None:
        colors = [LEG_COLORS[k % len(LEG_COLORS)] for k in range(values.shape[1])]
        self._log(entity, rr.SeriesLines(names=names, colors=colors), static=True)
        idx = first + np.arange(values.shape[0])
        self._columns(entity, [rr.TimeColumn(POSE_TIMELINE, sequence=idx)],
                      rr.Scalars.columns(scalars=values), values.shape[0])  # fmt: skip

    def log_residual_series(
        self, first: int, before: ArrayLike, after: ArrayLike, points: bool = False
    ) -> None:
        """Residuals (n, 6) per leg, or (n, 3m) per reflector coordinate [m], before and
        after, in um by pose (poses first..) under /residuals/{legs,points}_um (after)
        and /residuals/before_{legs,points}_um."""
        b = np.asarray(before, dtype=float) * 1e6
        a = np.asarray(after, dtype=float) * 1e6
        kind = "points" if points else "legs"
        if points:
            names = [f"target {k // 3 + 1} {'xyz'[k % 3]}" for k in range(a.shape[1])]
        else:
            names = [f"leg {i + 1}" for i in range(a.shape[1])]
        self._series(f"residuals/{kind}_um", first, a, names)
        self._series(f"residuals/before_{kind}_um", first, b, names)
        self.layout.residuals = f"residuals/{kind}_um"

    def log_leg_charts(
        self, q: ArrayLike, before: ArrayLike, after: ArrayLike, marks: Sequence[int],
        marks_name: str,
    ) -> None:  # fmt: skip
        """The residuals (n, 6) [m] against the leg displacements q (n, 6) [m], before
        and after, the poses `marks` ringed (their legend entry `marks_name`)."""
        q_m = np.asarray(q, dtype=float)
        for name, r, when in ((BEFORE_CHART, before, "before (nominal)"),
                              (LEG_RESIDUALS, after, "after")):  # fmt: skip
            chart = leg_residual_chart(q_m, np.asarray(r, dtype=float), marks, marks_name)
            self.log_chart(name, f"leg residual {when} [µm] vs displacement [mm]", chart)

    def log_held_out_rms(self, labels: Sequence[str], before: ArrayLike, after: ArrayLike,
                         what: str) -> None:  # fmt: skip
        """Held-out residual RMS (k,) [m] per leg or reflector (`labels`), before and after,
        as a static chart in mm on a log axis (before is often ten times after)."""
        b = np.asarray(before, dtype=float) * 1e3
        a = np.asarray(after, dtype=float) * 1e3
        x = np.arange(1, a.size + 1, dtype=float)
        series = [Series("before (nominal)", x, b, _BEFORE, marker=3.5),
                  Series("after", x, a, _AFTER, marker=3.5)]  # fmt: skip
        chart = Chart(
            Axis(f"{what} (" + ", ".join(labels) + ")", 0.5, a.size + 0.5),
            Axis.fit("mm", np.concatenate([a, b]), log=True),
            series,
            caption="over every held-out pose, frames re-registered",
        )
        self.log_chart(HELD_OUT_CHART, f"held-out residual RMS per {what} [mm, log]", chart)

    def log_parameter_bars(self, change: ArrayLike, std: ArrayLike) -> None:
        """Bars of the joints' and leg offsets' change from the nominal and their std
        (k,) [m], in um (the leg scales, in ppm, are in the parameters text)."""
        for name, values, color in (("change_um", change, (240, 140, 20)),
                                    ("std_um", std, (30, 100, 220))):  # fmt: skip
            bars = rr.BarChart(np.asarray(values, float) * 1e6, color=color)
            self._log(f"parameters/{name}", bars, static=True)
        self.layout.bars = True


def _series_tab(layout: RunLayout) -> list[rrb.View]:
    views: list[rrb.View] = []
    if layout.residuals is not None:
        unit = "leg" if layout.residuals.endswith("legs_um") else "coordinate"
        before = layout.residuals.replace("residuals/", "residuals/before_")
        views += [
            rrb.TimeSeriesView(origin=f"/{layout.residuals}",
                               name=f"residual per {unit} after [µm] by pose"),
            rrb.TimeSeriesView(origin=f"/{before}",
                               name=f"residual per {unit} before (nominal) [µm] by pose"),
        ]  # fmt: skip
    if "held_out" in layout.validations:
        for part, unit in (("position_mm", "position [mm]"), ("rotation_rad", "rotation [rad]")):
            views.append(rrb.TimeSeriesView(origin=f"/validation/held_out/after/{part}",
                                            name=f"held-out pose error after: {unit}"))  # fmt: skip
    if layout.bars:
        views += [
            rrb.BarChartView(origin="/parameters/change_um",
                             name="parameter change identified - nominal [µm]"),
            rrb.BarChartView(origin="/parameters/std_um", name="parameter std [µm]"),
        ]  # fmt: skip
    return views


def report_blueprint(layout: RunLayout) -> rrb.Blueprint:
    """The report's layout: the scene and the texts on the left; on the right the leg
    residuals before/after against displacement, the held-out figures, then tabs."""
    scene: list[rrb.View] = [_scene_view(layout)] if layout.scene else []
    if layout.scene and layout.validations:
        scene.append(_validation_scene(layout))
    left = [p for p in (_tabs_or_view(scene), _tabs_or_view(_texts(layout))) if p is not None]
    rows: list[rrb.Container | rrb.View] = []
    series = _series_tab(layout)
    top: list[rrb.Container | rrb.View] = [
        v for v in (_chart(layout, BEFORE_CHART), _chart(layout, LEG_RESIDUALS)) if v
    ]
    if not top and series:
        top = list(series[:2])  # point data: the residuals by pose, before and after
        series = series[2:]
    middle: list[rrb.Container | rrb.View] = [
        v for v in (_chart(layout, HELD_OUT_CHART), _chart(layout, VALIDATION)) if v
    ]
    accuracy = _accuracy_views(layout)
    convergence = _chart(layout, CONVERGENCE)
    if len(middle) < 2 and accuracy:
        middle.append(rrb.Tabs(*accuracy))
        accuracy = []
    rest: list[rrb.View] = [*accuracy, *([convergence] if convergence else []), *series]
    for row in (top, middle):
        if row:
            rows.append(rrb.Horizontal(*row))
    bottom = _tabs_or_view(rest)
    if bottom is not None:
        rows.append(bottom)
    columns: list[rrb.Container | rrb.View] = []
    if left:
        columns.append(rrb.Vertical(*left, row_shares=[3, 2][: len(left)]))
    if rows:
        columns.append(rrb.Vertical(*rows))
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=[1, 1][: len(columns)]),
        rrb.TimePanel(state="collapsed", timeline=POSE_TIMELINE, play_state="following"),
        collapse_panels=True,
    )
