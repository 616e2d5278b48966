"""Static x-y charts drawn in a Rerun 2D view: `Axis`, `Series`, `Chart`.

Rerun plots scalars only against a timeline, and a view cannot choose its timeline (the
time panel's is the one of every view), so a plot against anything else (iteration, leg
displacement, noise level) would be empty at first sight on the run's `pose` timeline.
These charts are static Points2D and LineStrips2D on a fixed canvas instead, with their
own ticks, axis titles and legend; they show the same whatever the time cursor.

Canvas: x in [0, WIDTH], y in [0, HEIGHT] with y down (the 2D view's image convention),
so a value is drawn at HEIGHT - fraction * HEIGHT. Line widths and marker sizes are in
UI points, so they keep their size when the view is zoomed; text is the labels of
invisible points, which Rerun centres just below the point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Color = tuple[int, int, int]

WIDTH = 160.0
HEIGHT = 80.0
# Room around the plot for tick labels and axis titles [canvas units]; the legend rows
# add to the top.
_LEFT, _RIGHT, _TOP, _BOTTOM = 22.0, 8.0, 4.0, 19.0
_INK: Color = (70, 70, 70)
_GRID: Color = (226, 226, 226)
# Text is drawn in UI pixels, the canvas scales with the panel: these assume the smallest
# panel of the layouts, about 2 pixels per canvas unit (a chart ~380 px wide).
_TEXT_DROP = 3.5  # a label hangs below its point: lift it by about half a line
_CHAR = 4.0  # width of one character of a label
_ROW = 14.0  # height of one legend row


def _ui(points: ArrayLike) -> Any:
    return rr.Radius.ui_points(points)


def _nice_step(span: float, count: int) -> float:
    """A 1-2-5 step giving about `count` intervals over `span`."""
    raw = span / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if raw <= m * power:
            return m * power
    return 10.0 * power


def tick_text(value: float) -> str:
    """A short tick label: 0.001, 2.5, 300, 20000, 1e-06 as 1e-6, 1e+07 as 1e7."""
    if value == 0.0:
        return "0"
    if 1e-3 <= abs(value) < 1e5:
        return f"{value:.4g}" if abs(value) >= 1 else f"{value:.3g}"
    return f"{value:.0e}".replace("e-0", "e-").replace("e+0", "e").replace("e+", "e")


@dataclass(frozen=True)
class Axis:
    """One axis: its title (with the unit), range in data units, linear or log10.

    Attributes:
        title: e.g. "tracker position noise sigma [um]".
        lo, hi: the range shown (positive for a log axis).
        log: log10 axis (ticks at decades, or 1-2-5 within less than two decades).
    """

    title: str
    lo: float
    hi: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.hi > self.lo):
            raise ValueError(f"axis {self.title!r}: need lo < hi, got {self.lo}, {self.hi}")
        if self.log and self.lo <= 0.0:
            raise ValueError(f"axis {self.title!r}: a log axis needs lo > 0, got {self.lo}")

    @classmethod
    def fit(cls, title: str, values: ArrayLike, log: bool = False, zero: bool = False) -> Axis:
        """The axis of `values` with a margin; `zero` keeps 0 inside a linear axis.

        Non-finite values (and non-positive ones on a log axis) are ignored; nothing left
        gives the range [1, 10] (log) or [-1, 1].
        """
        v = np.asarray(values, dtype=float).ravel()
        v = v[np.isfinite(v) & (v > 0.0)] if log else v[np.isfinite(v)]
        if log:
            if v.size == 0:
                return cls(title, 1.0, 10.0, True)
            lo, hi = math.log10(float(v.min())), math.log10(float(v.max()))
            pad = max(0.08 * (hi - lo), 0.15)
            return cls(title, 10.0 ** (lo - pad), 10.0 ** (hi + pad), True)
        if v.size == 0:
            return cls(title, -1.0, 1.0)
        lo, hi = float(v.min()), float(v.max())
        if zero:
            lo, hi = min(lo, 0.0), max(hi, 0.0)
        span = hi - lo
        pad = 0.06 * span if span > 0.0 else max(abs(hi), 1.0) * 0.5
        return cls(title, lo - pad, hi + pad)

    def fraction(self, values: ArrayLike) -> Array:
        """Where values fall on the axis, 0 at lo and 1 at hi (not clipped)."""
        v = np.asarray(values, dtype=float)
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                out: Array = (np.log10(v) - math.log10(self.lo)) / math.log10(self.hi / self.lo)
            return out
        linear: Array = (v - self.lo) / (self.hi - self.lo)
        return linear

    def ticks(self) -> list[float]:
        """Tick values inside [lo, hi]."""
        if not self.log:
            step = _nice_step(self.hi - self.lo, 5)
            first = math.ceil(self.lo / step - 1e-9)
            return [k * step for k in range(first, math.floor(self.hi / step + 1e-9) + 1)]
        lo, hi = math.log10(self.lo), math.log10(self.hi)
        if hi - lo < 2.0:
            mantissas = (1.0, 2.0, 5.0) if hi - lo >= 0.7 else (1.0, 1.5, 2.0, 3.0, 5.0, 7.0)
            out = [
                m * 10.0**e
                for e in range(math.floor(lo), math.ceil(hi) + 1)
                for m in mantissas
                if self.lo <= m * 10.0**e <= self.hi
            ]
            return out
        every = max(1, math.ceil((math.floor(hi) - math.ceil(lo) + 1) / 7))
        return [10.0**e for e in range(math.ceil(lo), math.floor(hi) + 1) if e % every == 0]


@dataclass(frozen=True)
class Series:
    """One data series: markers and/or a line through them, named in the legend.

    x, y: (n,) data values; points at non-finite values (or non-positive on a log axis)
    are left out. width: line width [UI points], marker: marker radius [UI points] (0 for
    none). draw_order: later on top.
    """

    name: str  # "" keeps it out of the legend
    x: ArrayLike
    y: ArrayLike
    color: Color
    line: bool = True
    width: float = 1.2
    marker: float = 2.5
    draw_order: float = 10.0


@dataclass(frozen=True)
class Chart:
    """Axes, series, reference lines (horizontal, at y values: legend name or "", value,
    color) and a caption line under the x title."""

    x: Axis
    y: Axis
    series: Sequence[Series]
    references: Sequence[tuple[str, float, Color]] = field(default_factory=tuple)
    legend: bool = True
    caption: str = ""

    def legend_rows(self) -> list[list[tuple[str, Color]]]:
        """The legend's entries packed into rows as wide as the plot."""
        entries = [(s.name, s.color) for s in self.series if s.name] + [
            (name, color) for name, _, color in self.references if name
        ]
        rows: list[list[tuple[str, Color]]] = []
        used = WIDTH + 1.0
        for name, color in entries if self.legend else []:
            width = _CHAR * len(name) + 6.0
            if used + width > WIDTH and (not rows or rows[-1]):
                rows.append([])
                used = 0.0
            rows[-1].append((name, color))
            used += width
        return rows

    @property
    def top(self) -> float:
        """Room above the plot [canvas units]: the legend rows and the y title."""
        return _TOP + _ROW * max(len(self.legend_rows()), 1)

    def canvas(self, x: ArrayLike, y: ArrayLike) -> Array:
        """(n, 2) canvas points of data (x, y)."""
        out: Array = np.stack(
            [WIDTH * self.x.fraction(x), HEIGHT * (1.0 - self.y.fraction(y))], axis=-1
        )
        return out

    def view(self, origin: str, name: str) -> rrb.Spatial2DView:
        """The 2D view that shows the chart logged at `origin`, framed on the canvas."""
        return rrb.Spatial2DView(
            origin=origin,
            name=name,
            visual_bounds=rrb.VisualBounds2D(
                x_range=(-_LEFT, WIDTH + _RIGHT),
                y_range=(-self.top, HEIGHT + _BOTTOM + (11.0 if self.caption else 0.0)),
            ),
        )

    def archetypes(self) -> list[tuple[str, Any]]:
        """(relative entity path, archetype) pairs, all to be logged static: "frame" (grid,
        reference lines, box), "lines" and "markers" of the series, "text" (ticks, titles,
        caption and the legend's markers and names). Four entities a chart: the viewer
        ingests a recording chunk by chunk, and a chart should not cost fifty."""
        out: list[tuple[str, Any]] = [("frame", self._frame())]
        strips, colors, widths, names = [], [], [], []
        points, point_colors, radii = [], [], []
        for s in sorted(self.series, key=lambda s: s.draw_order):
            pts = self._points(s)
            if pts is None:
                continue
            if s.line and pts.shape[0] > 1:
                strips.append(pts)
                colors.append(s.color)
                widths.append(s.width)
                names.append(s.name)
            if s.marker > 0.0:
                points.append(pts)
                point_colors += [s.color] * pts.shape[0]
                radii += [s.marker] * pts.shape[0]
        if strips:
            out.append(("lines", rr.LineStrips2D(
                strips, colors=colors, radii=_ui(np.array(widths)), labels=names,
                show_labels=False, draw_order=10.0,
            )))  # fmt: skip
        if points:
            out.append(("markers", rr.Points2D(
                np.concatenate(points), colors=point_colors, radii=_ui(np.array(radii)),
                draw_order=11.0,
            )))  # fmt: skip
        out.append(("text", self._text()))
        return out

    # --- parts -----------------------------------------------------------------------

    def _frame(self) -> Any:
        """Grid lines at the ticks, reference lines, and the box, in that order."""
        strips, colors, widths = [], [], []
        for t in self.x.ticks():
            x = float(WIDTH * self.x.fraction(t))
            strips.append([[x, 0.0], [x, HEIGHT]])
        for t in self.y.ticks():
            y = float(HEIGHT * (1.0 - self.y.fraction(t)))
            strips.append([[0.0, y], [WIDTH, y]])
        colors += [_GRID] * len(strips)
        widths += [0.5] * len(strips)
        for _, value, color in self.references:
            y = float(HEIGHT * (1.0 - self.y.fraction(value)))
            if 0.0 <= y <= HEIGHT:
                strips.append([[0.0, y], [WIDTH, y]])
                colors.append(color)
                widths.append(0.9)
        strips.append([[0.0, 0.0], [WIDTH, 0.0], [WIDTH, HEIGHT], [0.0, HEIGHT], [0.0, 0.0]])
        colors.append(_INK)
        widths.append(0.6)
        return rr.LineStrips2D(strips, colors=colors, radii=_ui(np.array(widths)),
                               draw_order=1.0)  # fmt: skip

    def _text(self) -> Any:
        """Tick labels, axis titles, caption, legend: labels of points (legend markers
        visible, in their series' colours; the others too small to see, in ink)."""
        xt, yt = self.x.ticks(), self.y.ticks()
        points = [[float(WIDTH * self.x.fraction(t)), HEIGHT + 1.0] for t in xt]
        points += [[-9.0, float(HEIGHT * (1.0 - self.y.fraction(t))) - _TEXT_DROP] for t in yt]
        labels = [tick_text(v) for v in (*xt, *yt)]
        # The y title sits above the y tick labels, left of the legend rows.
        points += [[WIDTH / 2, HEIGHT + 9.0], [-9.0, -_ROW + 2.0]]
        labels += [self.x.title, self.y.title]
        if self.caption:
            points.append([WIDTH / 2, HEIGHT + 20.0])
            labels.append(self.caption)
        colors: list[Color] = [_INK] * len(points)
        radii = [0.01] * len(points)
        for point, name, color in self._legend():
            points.append(point)
            labels.append(name)
            colors.append(color)
            radii.append(3.0)
        return rr.Points2D(points, colors=colors, radii=_ui(np.array(radii)), labels=labels,
                           show_labels=True, draw_order=30.0)  # fmt: skip

    def _points(self, s: Series) -> Array | None:
        """The canvas points of a series' drawable values, clipped to the plot."""
        x = np.asarray(s.x, dtype=float).ravel()
        y = np.asarray(s.y, dtype=float).ravel()
        ok = np.isfinite(x) & np.isfinite(y)
        for axis, v in ((self.x, x), (self.y, y)):
            if axis.log:
                ok &= v > 0.0
        if not ok.any():
            return None
        # The canvas has no clipping of its own.
        out: Array = np.clip(self.canvas(x[ok], y[ok]), [0.0, 0.0], [WIDTH, HEIGHT])
        return out

    def _legend(self) -> list[tuple[list[float], str, Color]]:
        """Rows above the plot: a marker per entry, its name centred below it in its
        colour, the entries of a row spread by the length of their names."""
        out = []
        for r, row in enumerate(reversed(self.legend_rows())):
            widths = [_CHAR * len(name) + 6.0 for name, _ in row]
            gap = max(0.0, (WIDTH - sum(widths)) / len(row))
            x = 0.5 * gap
            for (name, color), w in zip(row, widths, strict=True):
                out.append(([x + 0.5 * w, -_TOP - _ROW * (r + 1) + 2.0], name, color))
                x += w + gap
        return out


def colour_scale(values: ArrayLike, lo: float, hi: float) -> NDArray[np.uint8]:
    """(n, 3) colours from blue (lo) through green and yellow to red (hi), clipped."""
    v = np.asarray(values, dtype=float)
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.zeros_like(v)
    stops = np.array(
        [[49, 54, 149], [69, 117, 180], [116, 196, 118], [254, 224, 95], [215, 48, 39]], float
    )
    pos = t * (len(stops) - 1)
    k = np.minimum(np.floor(pos).astype(int), len(stops) - 2)
    f = (pos - k)[..., None]
    out: NDArray[np.uint8] = np.round(stops[k] * (1.0 - f) + stops[k + 1] * f).astype(np.uint8)
    return out
