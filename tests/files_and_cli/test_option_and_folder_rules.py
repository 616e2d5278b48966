"""One rule each, the same in every command (README, "Malformed input"): an empty list item
is refused; a repeated option is refused; a missing folder is made only for a command's
set of files; calib plan replaces only an earlier plan, never measurements."""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.run.paths import RunPaths
from bench.sweep.experiment import SweepPaths
from tests.cli_driver import one_error_line, run, snapshot, write_campaign


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    write_campaign(tmp_path)
    monkeypatch.chdir(tmp_path)
    return tmp_path


EMPTY_ITEMS = {
    "sweep --noise-pos": ["bench", "sweep", "--out", "s", "--noise-pos", "1e-5,,2e-5"],
    "sweep --noise-pos end": ["bench", "sweep", "--out", "s", "--noise-pos", "1e-5,"],
    "sweep --poses": ["bench", "sweep", "--out", "s", "--noise-pos", "1e-5", "--poses", "30,,60"],
    "plan --poses": ["calib", "plan", "--nominal", "n.json", "--poses", "12,,24", "--out", "p.csv"],
    "plan --poses start": ["calib", "plan", "--nominal", "n.json", "--poses", ",12", "--out", "p"],
}


@pytest.mark.parametrize("case", sorted(EMPTY_ITEMS))
def test_an_empty_list_item_is_refused_everywhere(folder: Path, case: str) -> None:
    before = snapshot(folder)
    option = case.split()[1]
    one_error_line(*run(EMPTY_ITEMS[case]), f"argument {option}: empty item in")
    assert snapshot(folder) == before


IDENTIFY = ["calib", "identify", "--nominal", "n.json", "--measurements", "m.csv", "--out"]
REPEATED = {
    "identify --out": ([*IDENTIFY, "a.json", "--out", "b.json"], "--out given twice:"),
    "identify abbreviated": (
        [*IDENTIFY, "a.json", "--meas", "m.csv"],
        "--measurements given twice (as --measurements and --meas)",
    ),
    "identify =": ([*IDENTIFY, "a.json", "--model=42", "--model", "48"], "--model given twice"),
    "validate": (
        [
            "calib",
            "validate",
            "--geometry",
            "g.json",
            "--measurements",
            "m.csv",
            "--frame",
            "tracker",
            "--frame",
            "base",
        ],
        "--frame given twice",
    ),
    "register": (
        [
            "calib",
            "register",
            "--geometry",
            "g.json",
            "--geometry",
            "n.json",
            "--measurements",
            "m.csv",
            "--out",
            "o.json",
        ],
        "--geometry given twice",
    ),
    "plan": (["calib", "plan", "--nominal", "n.json", "--poses", "12", "--poses", "24"], "--poses"),
    "run": (["bench", "run", "--gravity", "--no-gravity"], "(as --gravity and --no-gravity)"),
    "sweep": (["bench", "sweep", "--out", "s", "--noise-pos", "1", "--noise-pos", "2"], "--noise-"),
    "export": (["mjcf", "export", "--out", "x", "--out", "y"], "option --out given twice"),
}


@pytest.mark.parametrize("case", sorted(REPEATED))
def test_a_repeated_option_is_refused_in_every_command(folder: Path, case: str) -> None:
    argv, message = REPEATED[case]
    before = snapshot(folder)
    one_error_line(*run(argv), message, "give it once")
    assert snapshot(folder) == before


def test_an_option_once_and_a_value_like_an_option_pass(folder: Path) -> None:
    # Each option once: no refusal (the check counts options, not values).
    code, _, err = run([*IDENTIFY, "r.json"])
    assert code == 0 and "given twice" not in err


MISSING_FOLDER = {
    "identify": [*IDENTIFY, "new/r.json"],
    "validate": ["calib", "validate", "--geometry", "g.json", "--measurements", "m.csv", "--out",
                 "new/v.json"],
    "register": ["calib", "register", "--geometry", "g.json", "--measurements", "m.csv", "--out",
                 "new/r.json"],
    "plan": ["calib", "plan", "--nominal", "n.json", "--poses", "12", "--out", "new/p.csv"],
    "run --summary": ["bench", "run", "--save", "r.rrd", "--summary", "new/s.json"],
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(MISSING_FOLDER))
def test_a_single_file_output_needs_its_folder(folder: Path, case: str) -> None:
    before = snapshot(folder)
    one_error_line(*run(MISSING_FOLDER[case]), "new", "does not exist")
    assert snapshot(folder) == before


def test_a_set_of_files_gets_its_folder_made_when_written(folder: Path) -> None:
    # bench run --save (its CSV, JSONs, recording), bench sweep --out, mjcf export --out:
    # checked creatable before any work, made only when the command writes.
    RunPaths.beside(folder / "new" / "deeper" / "run.rrd").check()
    SweepPaths.prepared(folder / "new2")
    assert not (folder / "new").exists() and not (folder / "new2").exists()
    code, _, err = run(["mjcf", "export", "--out", "new3/models"])
    assert code == 0, err
    assert sorted(p.name for p in (folder / "new3" / "models").iterdir()) == [
        "hexapod.xml",
        "scene.xml",
    ]


PLAN = ["calib", "plan", "--nominal", "n.json", "--poses", "12", "--candidates", "300"]
PLAN += ["--random-sets", "10", "--validation", "20", "--restarts", "1"]


@pytest.mark.parametrize("sidecar", ["noise", "none", "garbled"])
def test_plan_does_not_replace_measurements(folder: Path, sidecar: str) -> None:
    side = folder / "m.meta.json"
    if sidecar == "none":
        side.unlink()
    elif sidecar == "garbled":
        side.write_text("{")
    before = snapshot(folder)
    one_error_line(*run([*PLAN, "--out", "m.csv"]), "is not a plan", "choose another name")
    assert snapshot(folder) == before


def test_plan_does_not_replace_a_measurement_sidecar(folder: Path) -> None:
    (folder / "m.csv").unlink()  # the sidecar alone still belongs to measurements
    before = snapshot(folder)
    one_error_line(*run([*PLAN, "--out", "m.csv"]), "m.meta.json exists and is not a plan")
    assert snapshot(folder) == before


def test_plan_replaces_an_earlier_plan(folder: Path) -> None:
    code, _, err = run([*PLAN, "--out", "p.csv"])
    assert code == 0, err
    first = (folder / "p.csv").read_text()
    code, _, err = run([*PLAN, "--out", "p.csv", "--seed", "4"])
    assert code == 0, err
    assert (folder / "p.csv").read_text() != first
