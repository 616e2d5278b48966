"""Every command fed malformed files of every kind the project reads (table-driven).

Kinds: geometry (nominal JSON), result JSON, pose measurements, point measurements, pose
plans, sidecars (measurement noise, point noise, plan), the sweep journal. Commands:
`calib identify|validate|register|plan`, `bench run|sweep`, `mjcf export`. Each case
replaces one valid file by a malformed one and asserts: exit 2, exactly one `error:` line
naming the file and the field (or line and column), no traceback, nothing written, every
input unchanged.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import build_parser
from bench.sweep.cli import config_from_args
from bench.sweep.journal import Journal
from calib.files.design_json import design_to_dict
from calib.files.plan_csv import write_plan
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, write_point_csv
from calib.planning.candidates import PoseSet
from tests.cli_driver import one_error_line, run, snapshot, write_campaign

TARGETS = [[0.05, 0.02, 0.03], [-0.04, 0.05, 0.0], [0.0, -0.06, 0.02]]
SWEEP = ["bench", "sweep", "--out", "sw", "--noise-pos", "1e-5", "--executor", "serial"]
SWEEP += ["--simulator", "analytic", "--trials", "2", "--draws", "1", "--poses", "12"]


def _write_points_and_plan(folder: Path) -> None:
    """nt.json (nominal with targets), pt.csv (+ point noise sidecar), p.csv (+ plan sidecar),
    sw/sweep.journal.jsonl (the header of SWEEP's configuration)."""
    rng = np.random.default_rng(31)
    design = default_design()
    (folder / "nt.json").write_text(json.dumps({**design_to_dict(design), "targets": TARGETS}))
    p0, R0 = home_pose(design)
    p = p0 + rng.uniform(-0.02, 0.02, (15, 3))
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (15, 3))) @ R0
    y = np.einsum("nab,kb->nka", R, np.array(TARGETS)) + p[:, None, :]
    noise = {"point_noise": {"sigma_point": 1e-5, "distance_coefficient": 0.0,
                             "sigma_encoder": 1e-6}}  # fmt: skip
    write_point_csv(
        PointMeasurements(y, inverse_kinematics(design, p, R), noise), folder / "pt.csv"
    )
    write_plan(folder / "p.csv", design, PoseSet(p[:12], R[:12]), {"poses": 12, "criterion": "d"})
    args = build_parser(io.StringIO(), io.StringIO()).parse_args(SWEEP[1:])
    (folder / "sw").mkdir()
    Journal(folder / "sw" / "sweep.journal.jsonl", config_from_args(args)).close()


@pytest.fixture(scope="module")
def valid(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes | None]:
    """The valid files every case starts from (relative name -> bytes)."""
    folder = tmp_path_factory.mktemp("valid")
    write_campaign(folder)
    _write_points_and_plan(folder)
    return snapshot(folder)


# Commands by the file they read (FILE: the file a case replaces).
READERS: dict[str, dict[str, list[str]]] = {
    "n.json": {
        "identify": ["calib", "identify", "--nominal", "FILE", "--measurements", "m.csv",
                     "--out", "r.json"],
        "validate": ["calib", "validate", "--geometry", "g.json", "--measurements", "m.csv",
                     "--nominal", "FILE", "--out", "v.json"],
        "plan": ["calib", "plan", "--nominal", "FILE", "--poses", "12", "--out", "new.csv"],
        "export": ["mjcf", "export", "--out", "x", "--design", "FILE"],
    },
    "g.json": {
        "validate": ["calib", "validate", "--geometry", "FILE", "--measurements", "m.csv",
                     "--out", "v.json"],
        "register": ["calib", "register", "--geometry", "FILE", "--measurements", "m.csv",
                     "--out", "r.json"],
    },
    "m.csv": {
        "identify": ["calib", "identify", "--nominal", "n.json", "--measurements", "FILE",
                     "--out", "r.json"],
        "validate": ["calib", "validate", "--geometry", "g.json", "--measurements", "FILE",
                     "--out", "v.json"],
        "register": ["calib", "register", "--geometry", "g.json", "--measurements", "FILE",
                     "--out", "r.json"],
        "plan": ["calib", "plan", "--nominal", "n.json", "--evaluate", "FILE"],
    },
    "pt.csv": {
        "identify": ["calib", "identify", "--nominal", "nt.json", "--measurements", "FILE",
                     "--out", "r.json"],
        "validate": ["calib", "validate", "--geometry", "nt.json", "--measurements", "FILE",
                     "--out", "v.json"],
        "register": ["calib", "register", "--geometry", "nt.json", "--measurements", "FILE",
                     "--out", "r.json"],
        "plan": ["calib", "plan", "--nominal", "nt.json", "--evaluate", "FILE"],
    },
    "p.csv": {
        "run": ["bench", "run", "--plan", "FILE", "--save", "out/run.rrd"],
        "plan": ["calib", "plan", "--nominal", "n.json", "--evaluate", "FILE"],
    },
    "sw/sweep.journal.jsonl": {"sweep": SWEEP},
}  # fmt: skip
READERS["m.meta.json"] = {k: v for k, v in READERS["m.csv"].items() if k != "plan"}
for argv in READERS["m.meta.json"].values():
    argv[argv.index("FILE")] = "m.csv"
READERS["pt.meta.json"] = {k: [a.replace("FILE", "pt.csv") for a in v]
                           for k, v in READERS["pt.csv"].items() if k != "plan"}  # fmt: skip
READERS["p.meta.json"] = {"run": [a.replace("FILE", "p.csv") for a in READERS["p.csv"]["run"]]}


@dataclass(frozen=True)
class Bad:
    """One malformation: `edit` turns the valid bytes into the bad ones; `field` is what
    the message must name beside the file (a field, or a line and column)."""

    edit: Callable[[bytes], bytes]
    field: str


def _json(change: Callable[[dict[str, Any]], object]) -> Callable[[bytes], bytes]:
    """The valid JSON object changed in place by `change` (its return value is dropped)."""

    def edit(valid: bytes) -> bytes:
        data = json.loads(valid)
        change(data)
        return json.dumps(data).encode()

    return edit


def _set(key: str, value: object) -> Callable[[bytes], bytes]:
    return _json(lambda d: d.__setitem__(key, value))


def _const(text: bytes) -> Callable[[bytes], bytes]:
    return lambda _: text


WHOLE_FILE = {
    "empty": Bad(_const(b""), "empty"),
    "not utf-8": Bad(_const(b"\xff\xfe\x00x"), "not a UTF-8 text file"),
}
JSON_FILE = {
    **WHOLE_FILE,
    "not json": Bad(_const(b'{"base_joints": [[0'), "invalid JSON"),
    "nested": Bad(_const(b"[" * 5000 + b"]" * 5000), "nested deeper than 64 levels"),
    "NaN": Bad(_const(b'{"a": NaN}'), "non-finite number NaN"),
    "duplicate key": Bad(_const(b'{"a": 1, "a": 2}'), "duplicate key 'a'"),
}
GEOMETRY = {
    **JSON_FILE,
    "a list": Bad(_const(b"[1, 2]"), "expected a JSON object"),
    "missing": Bad(_json(lambda d: d.pop("leg_offsets")), "missing field leg_offsets"),
    "wrong type": Bad(_set("base_joints", "x"), "field base_joints: expected a list"),
    "five joints": Bad(_json(lambda d: d["platform_joints"].pop()), "platform_joints: expected 6"),
    "text number": Bad(_json(lambda d: d["leg_offsets"].__setitem__(2, "0.5")), "leg_offsets[2]"),
    "overflow": Bad(lambda v: v.replace(b'"leg_offsets": [', b'"leg_offsets": [1e400, '), ""),
    "bool": Bad(_json(lambda d: d.__setitem__("leg_scales", [True] * 6)), "leg_scales[0]"),
    "typo": Bad(_json(lambda d: d.__setitem__("leg_offset", d["leg_offsets"])), "leg_offset"),
    "stroke": Bad(_set("stroke", [0.1, -0.1]), "stroke"),
    "targets": Bad(_set("targets", [[0, 0]]), "targets[0]"),
}
GEOMETRY["overflow"] = Bad(GEOMETRY["overflow"].edit, "leg_offsets")
RESULT = {
    **GEOMETRY,
    "std length": Bad(_set("parameter_std", [1e-5] * 35), "parameter_std: expected 36"),
    "std huge": Bad(_set("parameter_std", [1e308] * 36), "parameter_std[0]"),
    "std negative": Bad(_set("parameter_std", [-1.0] * 36), "parameter_std[0]"),
    "model": Bad(_set("model", "36"), "field model"),
    "model 48": Bad(_set("model", 48), "field model"),
    "frames": Bad(_set("frame", "tracker"), "base_in_tracker"),
}


def _csv(change: Callable[[list[list[str]]], object]) -> Callable[[bytes], bytes]:
    def edit(valid: bytes) -> bytes:
        rows = [line.split(",") for line in valid.decode().splitlines()]
        change(rows)
        return ("\n".join(",".join(r) for r in rows) + "\n").encode()

    return edit


def _copy_column(rows: list[list[str]], k: int) -> None:
    """Column k once more at the end of every row (its header too)."""
    for row in rows:
        row.append(row[k])


def _cell(line: int, column: str, text: str) -> Callable[[bytes], bytes]:
    def change(rows: list[list[str]]) -> None:
        rows[line - 1][rows[0].index(column)] = text

    return _csv(change)


def _scale(columns: tuple[str, ...], factor: float) -> Callable[[bytes], bytes]:
    def change(rows: list[list[str]]) -> None:
        where = [rows[0].index(c) for c in columns]
        for row in rows[1:]:
            for k in where:
                row[k] = repr(float(row[k]) * factor)

    return _csv(change)


def _csv_cases(first: str, last: str) -> dict[str, Bad]:
    """The malformations of any measurement CSV, `first` and `last` two of its columns."""
    return {
        **WHOLE_FILE,
        "header only": Bad(_csv(lambda r: r.__delitem__(slice(1, None))), "no "),
        "renamed column": Bad(
            _csv(lambda r: r[0].__setitem__(r[0].index(last), "w")),
            f"line 1: missing column(s) {last}",
        ),
        "duplicated column": Bad(
            _csv(lambda r: _copy_column(r, r[0].index(last))),
            f"line 1: duplicated column(s) {last}",
        ),
        "text cell": Bad(_cell(3, first, "abc"), f"line 3, column {first}: not a number"),
        "empty cell": Bad(_cell(4, last, ""), f"line 4, column {last}: empty cell"),
        "nan": Bad(_cell(2, first, "nan"), f"line 2, column {first}: non-finite"),
        "inf": Bad(_cell(5, last, "-inf"), f"line 5, column {last}: non-finite"),
        "underscore": Bad(_cell(6, first, "0.0_1"), f"line 6, column {first}"),
        "short row": Bad(_csv(lambda r: r[4].pop()), "line 5:"),
        "blank row": Bad(_csv(lambda r: r.insert(3, [""])), "line 4: empty row"),
        "kilometre": Bad(_cell(7, first, "1e5"), f"line 7, column {first}"),
        "quoted": Bad(_cell(3, last, '"1'), f"line 3, column {last}"),
    }


MEASUREMENTS = {
    **_csv_cases("x", "q6"),
    "quaternion": Bad(_cell(6, "qw", "2.0"), "line 6, columns qw..qz: quaternion norm"),
    "millimetres": Bad(_scale(("x", "y", "z"), 1e3), "line 2, column q1"),
}
POINTS = {
    **_csv_cases("x1", "q6"),
    # A whole-file mistake: named by the misfit it makes, not by a line.
    "millimetres": Bad(_scale(("x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3"), 1e3), ""),
}
POINTS["millimetres"] = Bad(POINTS["millimetres"].edit, "wrong units (mm vs m?)")
PLANS = {
    **_csv_cases("x", "q6"),
    "another design": Bad(_cell(3, "q1", "0.0123"), "line 3"),
}
NOISE_SIDECAR = {
    **JSON_FILE,
    "a list": Bad(_const(b"[]"), "metadata must be a JSON object"),
    "noise text": Bad(_set("noise", "small"), "'noise' must be an object"),
    "unknown": Bad(_json(lambda d: d["noise"].__setitem__("sigma", 1)), "unknown field(s) sigma"),
    "negative": Bad(_json(lambda d: d["noise"].__setitem__("sigma_position", -1e-5)), "sigma_pos"),
    "text": Bad(_json(lambda d: d["noise"].__setitem__("sigma_encoder", "1e-6")), "sigma_enc"),
    "millimetres": Bad(_json(lambda d: d["noise"].__setitem__("sigma_position", 10.0)), "sigma_p"),
    "lacks": Bad(_json(lambda d: d["noise"].pop("sigma_rotation")), "sigma_rotation"),
}
POINT_SIDECAR = {
    **JSON_FILE,
    "noise text": Bad(_set("point_noise", 3), "point_noise"),
    "negative": Bad(_json(lambda d: d["point_noise"].__setitem__("sigma_point", -1)), "sigma_p"),
    "unknown": Bad(_json(lambda d: d["point_noise"].__setitem__("x", 1)), "unknown field(s) x"),
}
PLAN_SIDECAR = {
    **JSON_FILE,
    "no plan key": Bad(_const(b'{"noise": {}}'), "no 'plan' key"),
    "poses": Bad(_json(lambda d: d["plan"].__setitem__("poses", 13)), "13"),
    "trace": Bad(_json(lambda d: d["plan"].__setitem__("trace", 3)), "trace"),
}
JOURNAL = {
    "not utf-8": Bad(_const(b"\xff\xfe\n"), "not UTF-8 text"),
    "header": Bad(_const(b"{journal\n{}\n"), "unreadable header"),
    "version": Bad(_const(b'{"journal": 99}\n{}\n'), "version 1"),
    "digest": Bad(lambda v: v.replace(b'"digest": "', b'"digest": "0') + b"{}\n", "another"),
    "corrupt": Bad(lambda v: v + b"{trial\n{}\n", "line 2: corrupt journal record"),
    "nested": Bad(lambda v: v + b"[" * 5000 + b"]" * 5000 + b"\n{}\n", "line 2: corrupt"),
    "record": Bad(lambda v: v + b'{"key": 1}\n', "line 2"),
}
KINDS: dict[str, dict[str, Bad]] = {
    "n.json": GEOMETRY,
    "g.json": RESULT,
    "m.csv": MEASUREMENTS,
    "pt.csv": POINTS,
    "p.csv": PLANS,
    "m.meta.json": NOISE_SIDECAR,
    "pt.meta.json": POINT_SIDECAR,
    "p.meta.json": PLAN_SIDECAR,
    "sw/sweep.journal.jsonl": JOURNAL,
}
# Cases that are no error by design, and why.
VALID_BY_DESIGN = {
    ("p.csv", "another design", "plan"): "plan --evaluate scores the poses; q columns ignored",
    ("pt.csv", "millimetres", "plan"): "a point file's poses are its encoders' FK; points unused",
}
CASES = [
    (name, bad, command)
    for name, bads in KINDS.items()
    for bad in sorted(bads)
    for command in sorted(READERS[name])
    if (name, bad, command) not in VALID_BY_DESIGN
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "bad", "command"), CASES)
def test_a_malformed_file_is_one_line_naming_it_and_nothing_is_written(
    valid: dict[str, bytes | None],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    name: str,
    bad: str,
    command: str,
) -> None:
    for rel, data in valid.items():
        path = tmp_path / rel
        if data is None:
            path.mkdir(parents=True, exist_ok=True)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
    case = KINDS[name][bad]
    target = tmp_path / name
    target.write_bytes(case.edit(valid[name] or b""))
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    argv = [name if a == "FILE" else a for a in READERS[name][command]]
    code, out, err = run(argv)
    one_error_line(code, out, err, name, case.field)
    assert snapshot(tmp_path) == before
