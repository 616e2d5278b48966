"""A recording's default layout read back from the `.rrd`, and what its views would show.

`read_layout` parses the blueprint store (the views: kind, title, origin, contents
query; the time panel's timeline), `empty_views` says which views would show nothing
at the default time cursor: the views follow the time panel's timeline (Rerun views
cannot choose one), and a finished recording opens with the cursor at the end of it.

A view "shows" an entity when its contents query selects it and the entity holds a
component the view draws (Points3D... for 3D, Scalars for time series...) that is
static or logged on that timeline at or before the cursor; a time series and a text
log need rows on the timeline itself (static ones are not plotted or listed).
"""

from __future__ import annotations

import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

# What each kind of view draws: an archetype name as it prefixes the component columns.
DRAWN: dict[str, tuple[str, ...]] = {
    "3D": ("Points3D", "LineStrips3D", "Arrows3D", "Boxes3D", "Mesh3D", "Ellipsoids3D"),
    "2D": ("Points2D", "LineStrips2D", "Arrows2D", "Boxes2D"),
    "TimeSeries": ("Scalars",),
    "BarChart": ("BarChart",),
    "TextDocument": ("TextDocument",),
    "TextLog": ("TextLog",),
}
_NEEDS_TIMELINE = ("TimeSeries", "TextLog")


@dataclass(frozen=True)
class View:
    """One view of a blueprint: its kind ("3D", "2D", "TimeSeries", ...), title, origin
    and contents query (the rules as written, with $origin)."""

    kind: str
    name: str
    origin: str
    contents: tuple[str, ...]

    def selects(self, entity: str) -> bool:
        """Whether the contents query selects `entity`: the most specific matching rule
        wins (an exact path over a subtree, a longer subtree over a shorter one)."""
        best: tuple[int, bool] | None = None
        for rule in self.contents:
            sign, _, pattern = rule.strip().partition(" ")
            if sign not in "+-" or not pattern:
                sign, pattern = "+", rule.strip()
            pattern = pattern.replace("$origin", self.origin.rstrip("/") or "")
            subtree = pattern.endswith("/**")
            root = pattern[:-3] if subtree else pattern
            root = "/" + root.strip("/")
            if subtree:
                matched = root == "/" or entity == root or entity.startswith(root + "/")
            else:
                matched = entity == root
            if matched:
                rank = 2 * len(root) + (0 if subtree else 1)
                if best is None or rank >= best[0]:
                    best = (rank, sign == "+")
        return best is not None and best[1]


@dataclass
class _Entity:
    archetypes: set[str] = field(default_factory=set)
    static: set[str] = field(default_factory=set)  # archetypes logged static
    times: dict[tuple[str, str], list[int]] = field(default_factory=dict)  # (archetype, tl)


def read_layout(path: str | os.PathLike[str]) -> tuple[list[View], str | None]:
    """The views of the recording's last blueprint and the time panel's timeline."""

    fields = _blueprint_fields(path)
    if not fields:
        return [], None
    views = []
    for entity, values in fields.items():
        if "ViewBlueprint:class_identifier" not in values:
            continue
        query = fields.get(f"{entity}/ViewContents", {}).get("ViewContents:query", [])
        views.append(
            View(
                kind=_last(values["ViewBlueprint:class_identifier"]),
                name=_last(values.get("ViewBlueprint:display_name", [""])),
                origin=_last(values.get("ViewBlueprint:space_origin", ["/"])),
                contents=tuple(_lasts(query) or ("$origin/**",)),
            )
        )
    timeline = fields.get("/time_panel", {}).get("TimePanelBlueprint:timeline")
    return sorted(views, key=lambda v: v.name), (_last(timeline) if timeline else None)


def _blueprint_fields(path: str | os.PathLike[str]) -> dict[str, dict[str, list[object]]]:
    """Per blueprint entity, its component columns (values in logging order) in the
    recording's last blueprint; empty without one."""
    from rerun.chunk import RrdReader

    reader = RrdReader(Path(path))
    stores = reader.blueprints()
    fields: dict[str, dict[str, list[object]]] = defaultdict(dict)
    if not stores:
        return fields
    for chunk in reader.stream(store=stores[-1]):
        batch = chunk.to_record_batch()
        for column in batch.schema.names:
            if ":" in column:
                fields[chunk.entity_path][column] = batch.column(column).to_pylist()
    return fields


def time_panel(path: str | os.PathLike[str]) -> dict[str, str]:
    """The time panel's settings in the recording's blueprint (the last value of each),
    e.g. {"timeline": "pose", "state": "1"} (the panel state's enum value: 1 hidden,
    2 collapsed, 3 expanded)."""
    panel = _blueprint_fields(path).get("/time_panel", {})
    return {k.split(":", 1)[1]: _last(v) for k, v in panel.items() if _lasts(v)}


def _lasts(column: list[object]) -> list[str]:
    """The last non-empty value of a column as a list of strings."""
    for value in reversed(column):
        if value:
            return [str(v) for v in value] if isinstance(value, list) else [str(value)]
    return []


def _last(column: list[object]) -> str:
    values = _lasts(column)
    return values[0] if values else ""


def _entities(path: str | os.PathLike[str]) -> dict[str, _Entity]:
    from rerun.chunk import RrdReader

    out: dict[str, _Entity] = defaultdict(_Entity)
    for chunk in RrdReader(Path(path)).stream():
        batch = chunk.to_record_batch()
        drawn = {c.split(":", 1)[0] for c in batch.schema.names if ":" in c}
        e = out[chunk.entity_path]
        e.archetypes |= drawn
        timelines = [t for t in chunk.timeline_names if t in batch.schema.names]
        if not timelines:
            e.static |= drawn
        for t in timelines:
            times = [int(v) for v in batch.column(t).cast("int64").to_pylist() if v is not None]
            for a in drawn:
                e.times.setdefault((a, t), []).extend(times)
    return out


def _cursor(entities: dict[str, _Entity], timeline: str | None) -> int | None:
    ends = [max(v) for e in entities.values() for (_, t), v in e.times.items()
            if t == timeline and v]  # fmt: skip
    return max(ends) if ends else None


def default_cursor(path: str | os.PathLike[str], timeline: str) -> int | None:
    """Where the time cursor stands when the finished recording opens: the end of
    `timeline` (None when nothing is logged on it)."""
    return _cursor(_entities(path), timeline)


def shown_entities(path: str | os.PathLike[str]) -> dict[str, list[str]]:
    """Per view title, the entities it shows at the default cursor (module docstring)."""
    views, timeline = read_layout(path)
    entities = _entities(path)
    cursor = _cursor(entities, timeline)
    out: dict[str, list[str]] = {}
    for view in views:
        drawn = DRAWN.get(view.kind, ())
        shown = []
        for name, e in sorted(entities.items()):
            if not view.selects(name):
                continue
            for a in e.archetypes & set(drawn):
                on_timeline = [] if timeline is None else e.times.get((a, timeline), [])
                visible = cursor is not None and any(t <= cursor for t in on_timeline)
                if visible or (a in e.static and view.kind not in _NEEDS_TIMELINE):
                    shown.append(name)
                    break
        out[view.name] = shown
    return out


def layout_problems(path: str | os.PathLike[str]) -> list[str]:
    """What a person would find wrong on the first screen, one line each: no layout or no
    timeline in it; a view showing nothing at the default cursor; an entity a view
    selects and could draw that is invisible there (logged only on another timeline)."""
    views, timeline = read_layout(path)
    if not views:
        return ["no default blueprint"]
    problems = [] if timeline else ["the time panel's timeline is not set"]
    shown = shown_entities(path)
    entities = _entities(path)
    for view in views:
        if not shown[view.name]:
            problems.append(f"view {view.name!r} ({view.kind} at {view.origin}) shows nothing")
        drawn = set(DRAWN.get(view.kind, ()))
        for name, e in sorted(entities.items()):
            if view.selects(name) and e.archetypes & drawn and name not in shown[view.name]:
                problems.append(f"view {view.name!r}: {name} is not shown at the default cursor")
    return problems
