"""Inputs and outputs the file system or the memory cannot take: names longer than the file
system allows, devices and pipes as inputs, JSON nested without end, files too large.

Each is one `error:` line before any work, exit 2, nothing written, inputs unchanged.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from calib.errors import InputError
from calib.files import textfile
from calib.files.textfile import MAX_JSON_DEPTH, read_json, read_text
from tests.cli_driver import one_error_line, run, snapshot, write_campaign

LONG = "a" * 300  # bytes: more than any Linux file system's 255


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    write_campaign(tmp_path)
    monkeypatch.chdir(tmp_path)
    return tmp_path


IDENTIFY = ["calib", "identify", "--nominal", "n.json", "--measurements", "m.csv"]
VALIDATE = ["calib", "validate", "--geometry", "g.json", "--measurements", "m.csv"]
REGISTER = ["calib", "register", "--geometry", "g.json", "--measurements", "m.csv"]
PLAN = ["calib", "plan", "--nominal", "n.json", "--poses", "12"]
OUTPUTS = {
    "identify": [*IDENTIFY, "--out", f"{LONG}.json"],
    "validate": [*VALIDATE, "--out", f"{LONG}.json"],
    "register": [*REGISTER, "--out", f"{LONG}.json"],
    "plan": [*PLAN, "--out", f"{LONG}.csv"],
    "export": ["mjcf", "export", "--out", LONG],
    "export-inside": ["mjcf", "export", "--out", f"{LONG}/x"],
    "run": ["bench", "run", "--save", f"{LONG}.rrd"],
    "run-folder": ["bench", "run", "--save", f"x/{LONG}/run.rrd"],
    "run-summary": ["bench", "run", "--save", "r.rrd", "--summary", f"{LONG}.json"],
    "sweep": ["bench", "sweep", "--noise-pos", "1e-5", "--out", LONG],
}


@pytest.mark.parametrize("case", sorted(OUTPUTS))
def test_an_output_name_too_long_is_one_line_before_any_work(folder: Path, case: str) -> None:
    before = snapshot(folder)
    one_error_line(*run(OUTPUTS[case]), "bytes, longer than the", "give a shorter name")
    assert snapshot(folder) == before


def test_a_name_that_fits_only_without_the_temporary_suffix_is_refused(folder: Path) -> None:
    # 250 bytes fit a file system of 255, but not the atomic write's `.NAME.XXXXXXXX.tmp`.
    name = "b" * 245 + ".json"
    one_error_line(*run([*IDENTIFY, "--out", name]), "250 bytes", "(255 less the 16")
    assert not (folder / name).exists()


DEVICES = {
    "identify --nominal": [*IDENTIFY[:3], "DEV", *IDENTIFY[4:], "--out", "r.json"],
    "identify --measurements": [*IDENTIFY[:5], "DEV", "--out", "r.json"],
    "validate --geometry": [*VALIDATE[:3], "DEV", *VALIDATE[4:]],
    "validate --measurements": [*VALIDATE[:5], "DEV"],
    "validate --nominal": [*VALIDATE, "--nominal", "DEV"],
    "register --geometry": [*REGISTER[:3], "DEV", *REGISTER[4:], "--out", "r.json"],
    "register --measurements": [*REGISTER[:5], "DEV", "--out", "r.json"],
    "plan --nominal": ["calib", "plan", "--nominal", "DEV", "--poses", "12", "--out", "p.csv"],
    "plan --evaluate": ["calib", "plan", "--nominal", "n.json", "--evaluate", "DEV"],
    "export --design": ["mjcf", "export", "--out", "x", "--design", "DEV"],
    "run --plan": ["bench", "run", "--plan", "DEV", "--save", "r.rrd"],
}


@pytest.mark.parametrize("kind", ["zero", "fifo"])
@pytest.mark.parametrize("case", sorted(DEVICES))
def test_a_device_or_pipe_as_input_is_refused(folder: Path, case: str, kind: str) -> None:
    # /dev/zero never ends; a FIFO without a writer would block the open for ever.
    device = "/dev/zero"
    if kind == "fifo":
        device = str(folder / "pipe")
        os.mkfifo(device)
    before = snapshot(folder)
    argv = [device if a == "DEV" else a for a in DEVICES[case]]
    one_error_line(*run(argv), device, "not a regular file")
    assert snapshot(folder) == before


def test_a_sidecar_that_is_a_device_is_refused(folder: Path) -> None:
    (folder / "m.meta.json").unlink()
    (folder / "m.meta.json").symlink_to("/dev/zero")
    one_error_line(*run([*IDENTIFY, "--out", "r.json"]), "m.meta.json", "not a regular file")
    assert not (folder / "r.json").exists()


def test_json_nested_without_end_is_refused_with_the_limit(folder: Path) -> None:
    (folder / "deep.json").write_text("[" * 100000 + "]" * 100000)
    argv = [*IDENTIFY[:3], "deep.json", *IDENTIFY[4:], "--out", "r.json"]
    one_error_line(*run(argv), "deep.json", f"nested deeper than {MAX_JSON_DEPTH} levels")
    # Brackets inside strings are text, not nesting; the limit itself is allowed.
    (folder / "ok.json").write_text('{"a": "' + "[" * 100 + '"}')
    assert read_json(folder / "ok.json") == {"a": "[" * 100}
    (folder / "edge.json").write_text("[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH)
    assert isinstance(read_json(folder / "edge.json"), list)


def test_a_file_larger_than_the_limit_is_refused_with_the_number(tmp_path: Path) -> None:
    path = tmp_path / "big.csv"
    path.write_text("x" * 101)
    with pytest.raises(InputError, match=r"big.csv: 101 bytes, more than the 100 bytes allowed"):
        read_text(path, limit=100)
    assert read_text(path, limit=101) == "x" * 101


def test_crlf_text_reads_as_before(tmp_path: Path) -> None:
    # Universal newlines, as Path.read_text gave: CRLF and CR lines read as LF.
    path = tmp_path / "t.csv"
    path.write_bytes(b"a,b\r\n1,2\r3,4\n")
    assert read_text(path) == "a,b\n1,2\n3,4\n"


SWEEP = ["bench", "sweep", "--out", "sw"]
COUNTS = {
    "run --poses": (["bench", "run", "--poses", "1000000000", "--save", "r.rrd"], "100000"),
    "run --validation": (["bench", "run", "--validation", "1000000000"], "100000"),
    "run --plan-poses": (["bench", "run", "--plan-poses", "1000000", "--save", "r.rrd"], "100000"),
    "sweep --poses": ([*SWEEP, "--noise-pos", "1e-5", "--poses", "60,1000001"], "100000"),
    "sweep --validation-poses": (
        [*SWEEP, "--noise-pos", "1e-5", "--validation-poses", "1000000"],
        "100000",
    ),
    "sweep --trials": ([*SWEEP, "--noise-pos", "1e-5,2e-5", "--trials", "100001"], "200000"),
    "sweep --draws": (
        [*SWEEP, "--noise-pos", "1e-5", "--draws", "1000", "--trials", "201"],
        "200000",
    ),
    "sweep --workers": ([*SWEEP, "--noise-pos", "1e-5", "--workers", "1000000"], "at most "),
    "plan --candidates": ([*PLAN, "--out", "p.csv", "--candidates", "1000000000"], "at most "),
    "plan --random-sets": ([*PLAN, "--out", "p.csv", "--random-sets", "10001"], "at most "),
    "plan --validation": ([*PLAN, "--out", "p.csv", "--validation", "100001"], "at most "),
    "sweep range": ([*SWEEP, "--noise-pos-range", "1e-6", "1e-5", "1000000000"], "200000"),
}


@pytest.mark.parametrize("case", sorted(COUNTS))
def test_a_count_that_would_exhaust_memory_is_refused_with_the_maximum(
    folder: Path, case: str
) -> None:
    argv, maximum = COUNTS[case]
    before = snapshot(folder)
    expected = maximum if maximum == "at most " else f"the {maximum} "
    one_error_line(*run(argv), case.split()[1] if "--" in case else "COUNT", expected)
    assert snapshot(folder) == before


@pytest.mark.parametrize("case", sorted(DEVICES))
def test_an_input_name_too_long_is_one_line(folder: Path, case: str) -> None:
    before = snapshot(folder)
    argv = [f"{LONG}.json" if a == "DEV" else a for a in DEVICES[case]]
    one_error_line(*run(argv), f"{LONG}.json: cannot read (File name too long)")
    assert snapshot(folder) == before


def test_a_csv_whose_sidecar_name_cannot_exist_reads_without_one(folder: Path) -> None:
    # 250 bytes fit; its sidecar's name (246 + ".meta.json") would not: there is none.
    name = "c" * 246 + ".csv"
    (folder / name).write_bytes((folder / "m.csv").read_bytes())
    code, _, err = run([*IDENTIFY[:5], name, "--out", "r.json"])
    assert code == 0 and "noise not given, assumed" in err + (folder / "r.json").read_text()
    for argv in (
        [*VALIDATE[:5], name],
        ["calib", "plan", "--nominal", "n.json", "--evaluate", name],
    ):
        code, _, err = run(argv)
        assert code == 0 and "Traceback" not in err, err


def test_a_csv_of_more_rows_than_allowed_is_refused_with_the_number(
    folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Short rows could pack forty million poses into the byte limit: rows are counted too.
    monkeypatch.setattr(textfile, "MAX_ROWS", 29)
    one_error_line(*run([*IDENTIFY, "--out", "r.json"]), "m.csv: 30 rows, more than the 29 poses")
    monkeypatch.setattr(textfile, "MAX_ROWS", 30)
    assert run([*IDENTIFY, "--out", "r.json"])[0] == 0


def test_more_targets_than_allowed_are_refused(folder: Path) -> None:
    nominal = json.loads((folder / "n.json").read_text())
    (folder / "t.json").write_text(json.dumps({**nominal, "targets": [[0, 0, 0]] * 1001}))
    argv = ["calib", "identify", "--nominal", "t.json", "--measurements", "m.csv"]
    one_error_line(*run([*argv, "--out", "r.json"]), "1001 targets, more than the 1000")
    header = ",".join(f"{a}{k}" for k in range(1, 1002) for a in "xyz")
    (folder / "p.csv").write_text(header + ",q1,q2,q3,q4,q5,q6\n")
    argv = ["calib", "identify", "--nominal", "n.json", "--measurements", "p.csv"]
    one_error_line(*run([*argv, "--out", "r.json"]), "p.csv: line 1: more than the 1000 targets")
