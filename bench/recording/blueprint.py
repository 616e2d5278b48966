"""The default layouts of the recordings, built from what was logged: `RunLayout`.

A person opening a recording sees its default blueprint first, so it is made to tell the
story at first sight: the 3D bench framed on the platform, the before/after table as
text, charts whose titles carry their units (and the arrows' exaggeration), and no
panel that is empty at the default time cursor.

Rerun views cannot choose a timeline (the time panel's is the one of every view), so the
time panel is set to `pose` and every view of the first screen shows static data or data
on `pose`: plots against iteration, leg displacement or noise are static charts
(bench.recording.chart). The identification's per-iteration Scalars stay on their own
`iteration` timeline in the recording for anyone who switches to it.

The layout is sent when the recording is closed (bench.recording.stream), because the
titles hold figures (the arrows' factors) known only once the content is logged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import rerun.blueprint as rrb
from numpy.typing import NDArray

from bench.recording.chart import Chart
from bench.recording.common import POSE_TIMELINE, TIMES

Array = NDArray[np.float64]
ACCURACY = "accuracy"
CHARTS = "charts"
# Views drawing one of these names as a chart (bench.recording.chart) under CHARTS/<name>.
CONVERGENCE, LEG_RESIDUALS, VALIDATION = "convergence", "leg_residuals", "validation"
PLAN_CHART = "plan_criterion"  # a run with a plan: the exchange's criterion per pass
_VALIDATION_NAMES = {"fk": "(a) FK", "bench": "(b) bench", "held_out": "held-out"}


def factor_text(factor: float) -> str:
    """1000 as 'x1000' with a multiplication sign (an error arrow's magnification)."""
    return f"{TIMES}{factor:g}"


@dataclass
class RunLayout:
    """What a run's recording holds, gathered by the Recorder while it logs.

    Attributes:
        scene: the bench geometry was logged (log_designs).
        hidden_factor, remaining_factor: the magnification of the joint-error arrows
            nominal -> true and true -> identified (None: not drawn).
        look_at: (3,) [m] the point the 3D view is framed on (the platform's mean pose).
        target_factor: the magnification of the reflectors' error arrows, if drawn.
        validations: name ("fk", "bench") -> (before, after) arrow factors.
        residuals: the residual series' entity ("residuals/legs_um" or points_um).
        residual_part: what one leg-space series is ("leg"; "chain" on PUS and RSS).
        bars: the parameter-error bar charts were logged.
        texts: the names of the text blocks under /log.
        charts: name -> (view title, bench.recording.chart.Chart) of the logged charts.
        accuracy: (position title, orientation title) of the accuracy map, if logged.
        accuracy_extent: half the size of the map's grid [m] (frames its views).
        tracker_frame: the tracker's own frame is drawn (the tracker stands in the room).
        plan: (planned, random validation) pose counts when a plan's poses were drawn
            (under /world/plan, shown in their own tab, not over the bench).
        extra_tabs: containers or views a subclass of the Recorder adds (e.g. a plan's):
            the run's layout becomes the first tab beside them.
        scene_title: the 3D view's title when not the bench's (a report has no truth).
    """

    scene: bool = False
    hidden_factor: float | None = None
    remaining_factor: float | None = None
    look_at: Array | None = None
    target_factor: float | None = None
    validations: dict[str, tuple[float, float]] = field(default_factory=dict)
    residuals: str | None = None
    residual_part: str = "leg"
    bars: bool = False
    texts: list[str] = field(default_factory=list)
    charts: dict[str, tuple[str, Chart]] = field(default_factory=dict)
    accuracy: tuple[str, str] | None = None
    accuracy_extent: float = 0.05
    tracker_frame: bool = False
    plan: tuple[int, int] | None = None
    extra_tabs: list[rrb.Container | rrb.View] = field(default_factory=list)
    scene_title: str | None = None

    @classmethod
    def generic(cls) -> RunLayout:
        """The layout of a typical run before anything is logged (no factors in titles)."""
        return cls(
            scene=True,
            validations={"fk": (1.0, 1.0), "bench": (1.0, 1.0)},
            residuals="residuals/legs_um",
            bars=True,
            texts=["table", "config"],
        )


def _scene_title(layout: RunLayout) -> str:
    """'bench [m]: ...' naming the colours and the arrows' factors, short enough (about
    105 characters) for the title bar of a half-screen view."""
    arrows = []
    if layout.hidden_factor is not None:
        arrows.append(f"{factor_text(layout.hidden_factor)} nominal→true (red)")
    if layout.remaining_factor is not None:
        arrows.append(f"{factor_text(layout.remaining_factor)} true→identified")
    if layout.target_factor is not None:
        arrows.append(f"reflectors {factor_text(layout.target_factor)}")
    title = "bench [m]: nominal grey, true green, identified orange"
    if arrows:
        title += "; arrows " + ", ".join(arrows)
    return title


def _bench_eye(layout: RunLayout) -> rrb.EyeControls3D:
    """The bench framed on the platform from the front right, a little above it."""
    platform = np.zeros(3) if layout.look_at is None else np.asarray(layout.look_at, float)
    # Aimed a little below the platform, so that the legs and the base are in the picture.
    target = platform * np.array([1.0, 1.0, 0.6])
    eye = target + np.array([0.8, -0.95, 0.55])
    return rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital, position=eye, look_target=target, eye_up=[0, 0, 1]
    )


def _scene_view(layout: RunLayout) -> rrb.Spatial3DView:
    """The bench, framed on the platform (_bench_eye)."""
    return rrb.Spatial3DView(
        origin="/world",
        # The validation arrows sit on top of each other at the platform, and so do the
        # planned poses: their own tabs.
        contents=[
            "+ /world/**",
            "- /world/validation_fk/**",
            "- /world/validation_bench/**",
            "- /world/plan/**",
        ],
        name=layout.scene_title or _scene_title(layout),
        eye_controls=_bench_eye(layout),
        line_grid=rrb.LineGrid3D(visible=True, spacing=0.1),
    )


def _plan_views(layout: RunLayout) -> list[rrb.View]:
    """The planned poses against the random validation targets, over the base, and the
    exchange's criterion chart (when the plan came with a trace)."""
    if layout.plan is None:
        return []
    planned, random = layout.plan
    views: list[rrb.View] = [
        rrb.Spatial3DView(
            origin="/world",
            # The base as each scene draws it: the UPS outline, a PUS's rails or an RSS's
            # crank circles, and the nominal base joints.
            contents=[
                "+ /world/plan/**",
                "+ /world/base/outline",
                "+ /world/base/paths/nominal",
                "+ /world/base/joints/nominal",
            ],
            name=f"plan [m]: {planned} planned poses (magenta), {random} random validation (cyan)",
            eye_controls=_bench_eye(layout),
            line_grid=rrb.LineGrid3D(visible=True, spacing=0.1),
        )
    ]
    chart = _chart(layout, PLAN_CHART)
    if chart is not None:
        views.append(chart)
    return views


def _validation_scene(layout: RunLayout) -> rrb.Spatial3DView:
    parts = [
        f"{_VALIDATION_NAMES.get(name, name)} {factor_text(b)} red, {factor_text(a)} blue"
        for name, (b, a) in layout.validations.items()
    ]
    return rrb.Spatial3DView(
        origin="/world",
        contents=[f"+ /world/validation_{name}/**" for name in layout.validations]
        + ["+ /world/platform/outline"],
        name="validation error [m], before/after: " + "; ".join(parts),
    )


def _texts(layout: RunLayout) -> list[rrb.View]:
    names = {
        "table": "before/after calibration [mm, rad]",
        "config": "configuration [m, rad]",
        "registration": "registration [mm, µrad]",
        "targets": "reflectors [mm]",
        "plan": "plan [m, rad]",
        "report": "calibration report [mm]",
        "parameters": "parameters: nominal, identified, std [mm, ppm]",
    }
    order: list[str] = [n for n in ("report", "table", "registration", "targets", "config")
                        if n in layout.texts]  # fmt: skip
    order += [n for n in layout.texts if n not in order]
    return [rrb.TextDocumentView(origin=f"/log/{n}", name=names.get(n, n)) for n in order]


def _chart(layout: RunLayout, name: str) -> rrb.View | None:
    if name not in layout.charts:
        return None
    title, chart = layout.charts[name]
    return chart.view(f"/{CHARTS}/{name}", title)


def _series_views(layout: RunLayout) -> list[rrb.View]:
    """Time series on the pose timeline, and the bar charts (static).

    Validation series after calibration only: beside the errors before (mm), those after
    (um) would be a flat line; the validation chart has both on a log scale.
    """
    views: list[rrb.View] = []
    if layout.residuals is not None:
        legs = layout.residuals.endswith("legs_um")
        unit = layout.residual_part if legs else "coordinate"
        views.append(rrb.TimeSeriesView(
            origin=f"/{layout.residuals}", name=f"residual per {unit} [µm] by pose"
        ))  # fmt: skip
    for name in layout.validations:
        label = _VALIDATION_NAMES.get(name, name)
        for part, unit in (("position_mm", "position [mm]"), ("rotation_rad", "rotation [rad]")):
            views.append(rrb.TimeSeriesView(
                origin=f"/validation/{name}/after/{part}", name=f"{label} after: {unit}"
            ))  # fmt: skip
    if layout.bars:
        for when in ("before", "after"):
            views.append(rrb.BarChartView(
                origin=f"/parameters/error_{when}_um", name=f"parameter error {when} [µm]"
            ))  # fmt: skip
    return views


def _accuracy_views(layout: RunLayout) -> list[rrb.View]:
    if layout.accuracy is None:
        return []
    position, orientation = layout.accuracy
    # The grid is centred on the origin; the colour bar stands at +1.6 extent along x.
    eye = layout.accuracy_extent * np.array([1.9, -3.3, 1.6])
    look = layout.accuracy_extent * np.array([0.4, 0.0, 0.0])
    return [
        rrb.Spatial3DView(
            origin=f"/{ACCURACY}/{part}",
            name=title,
            eye_controls=rrb.EyeControls3D(
                kind=rrb.Eye3DKind.Orbital, position=eye, look_target=look, eye_up=[0, 0, 1]
            ),
        )
        for part, title in (("position", position), ("orientation", orientation))
    ]


def _tabs_or_view(views: Sequence[rrb.View]) -> rrb.Container | rrb.View | None:
    if not views:
        return None
    if len(views) == 1:
        return views[0]
    return rrb.Tabs(*views)


def run_blueprint(layout: RunLayout) -> rrb.Blueprint:
    """The run's layout: the bench and the table on the left, the analysis on the right."""
    left: list[rrb.Container | rrb.View] = []
    scene: list[rrb.View] = [_scene_view(layout)] if layout.scene else []
    if layout.scene:
        scene += _plan_views(layout)
    if layout.scene and layout.validations:
        scene.append(_validation_scene(layout))
    texts = _texts(layout)
    for part in (_tabs_or_view(scene), _tabs_or_view(texts)):
        if part is not None:
            left.append(part)
    series = _series_views(layout)
    top = [v for v in (_chart(layout, CONVERGENCE), _chart(layout, LEG_RESIDUALS)) if v]
    middle: list[rrb.Container | rrb.View] = []
    validation = _chart(layout, VALIDATION)
    if validation is not None:
        middle.append(validation)
    accuracy = _accuracy_views(layout)
    if accuracy:
        middle.append(rrb.Tabs(*accuracy))
    elif series:
        # No map: the first series view (the residuals) takes its place in the middle row.
        middle.append(series.pop(0))
    rows: list[rrb.Container | rrb.View] = [rrb.Horizontal(*row) for row in (top, middle) if row]
    bottom = _tabs_or_view(series)
    if bottom is not None:
        rows.append(bottom)
    columns: list[rrb.Container | rrb.View] = []
    if left:
        columns.append(rrb.Vertical(*left, row_shares=[1, 1][: len(left)]))
    if rows:
        columns.append(rrb.Vertical(*rows))
    root: rrb.Container = rrb.Horizontal(*columns, column_shares=[1, 1][: len(columns)])
    if layout.extra_tabs:
        root = rrb.Tabs(rrb.Horizontal(*columns, column_shares=[1, 1][: len(columns)],
                                       name="run"), *layout.extra_tabs)  # fmt: skip
    return rrb.Blueprint(
        root,
        rrb.TimePanel(state="collapsed", timeline=POSE_TIMELINE, play_state="following"),
        collapse_panels=True,
    )


def sweep_blueprint(
    rows: Sequence[Sequence[tuple[str, str, Chart]]],
    texts: Sequence[tuple[str, str]],
    timeline: str,
) -> rrb.Blueprint:
    """The sweep's layout: one row of charts per number of poses (each (entity, title,
    Chart)), the text blocks (entity, title) beside them."""
    chart_rows = [
        rrb.Horizontal(
            *[c.view(f"/{e}", t) for e, t, c in row],
            column_shares=[3, 2, 2, 2][: len(row)],
        )
        for row in rows
    ]
    text_views = [rrb.TextDocumentView(origin=f"/{e}", name=t) for e, t in texts]
    columns: list[rrb.Container | rrb.View] = [rrb.Vertical(*chart_rows)]
    if text_views:
        columns.append(rrb.Vertical(*text_views) if len(text_views) > 1 else text_views[0])
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=[3, 1][: len(columns)]),
        # Every view is static (charts, text): the time panel would only show the series'
        # timeline (log10 of sigma in millidecades), which no view of the layout needs.
        rrb.TimePanel(state="hidden", timeline=timeline),
        collapse_panels=True,
    )
