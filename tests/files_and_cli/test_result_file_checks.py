"""A result file is an input: `calib validate` and `calib register` check every result field
(type, length against the model, range) as the nominal's, in one line naming the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from calib.errors import InputError
from calib.estimation.validation import geometry_variances
from calib.files.result_check import MAX_STD, check_result
from tests.cli_driver import one_error_line, run, snapshot, write_campaign


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """n.json, m.csv (+ sidecar) and r.json: the result `calib identify --model 42` wrote."""
    path = tmp_path_factory.mktemp("result")
    write_campaign(path)
    argv = ["calib", "identify", "--nominal", str(path / "n.json"), "--measurements"]
    code, _, err = run([*argv, str(path / "m.csv"), "--out", str(path / "r.json"), "--model", "42"])
    assert code == 0, err
    return path


def _result(folder: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((folder / "r.json").read_text())
    return data


def test_the_results_identify_writes_pass_unchanged(folder: Path) -> None:
    check_result(_result(folder), "r.json")
    base = ["calib", "validate", "--geometry", str(folder / "r.json")]
    code, _, err = run([*base, "--measurements", str(folder / "m.csv")])
    assert code == 0, err
    out = folder / "again.json"
    reg = ["calib", "register", "--geometry", str(folder / "r.json"), "--measurements"]
    code, _, err = run([*reg, str(folder / "m.csv"), "--out", str(out)])
    assert code == 0, err
    check_result(json.loads(out.read_text()), str(out))  # a re-registered result too
    out.unlink()


STD = [1e-5] * 42
EDITS: dict[str, tuple[dict[str, Any], str]] = {
    "std too short": ({"parameter_std": STD[:41]}, "parameter_std: expected 42 entries"),
    "std too long": ({"parameter_std": STD + [1e-5] * 6}, "parameter_std: expected 42 entries"),
    "std negative": ({"parameter_std": [-1e-5, *STD[1:]]}, "parameter_std[0]: -1e-05 is negat"),
    "std null": ({"parameter_std": None}, "parameter_std: expected a list, got NoneType"),
    "std object": ({"parameter_std": {}}, "parameter_std: expected a list, got dict"),
    "std text": ({"parameter_std": [*STD[:5], "1", *STD[6:]]}, "parameter_std[5]: expected a n"),
    "std 1e308": ({"parameter_std": [1e308] * 42}, f"more than {MAX_STD:g}; units?"),
    "std bool": ({"parameter_std": [True, *STD[1:]]}, "parameter_std[0]: expected a number"),
    "model text": ({"model": "36"}, "field model: expected 36, 42, 48, got '36'"),
    "model 99": ({"model": 99}, "field model: expected 36, 42, 48, got 99"),
    "model 48 no scales": ({"model": 48}, "48 identifies the leg scales, but there is no"),
    "model 36 on 42": ({"model": 36}, "parameter_std: expected 36 entries (model 36), got 42"),
    "no model": ({"model": None}, "field model: expected 36"),
    "iterations": ({"iterations": -1}, "field iterations: expected a whole number >= 0"),
    "residual rms": ({"residual_rms": "0.1"}, "field residual_rms: expected a finite number"),
    "condition": ({"condition_number": -3}, "field condition_number: expected a finite"),
    "status": ({"status": "ok"}, "field status: expected converged or max_iterations"),
    "method": ({"method": 3}, "field method: expected text"),
    "warnings": ({"warnings": [1]}, "field warnings[0]: expected text"),
    "notes": ({"notes": "x"}, "field notes: expected a list"),
    "outliers": ({"outlier_rows": [0]}, "field outlier_rows[0]: expected a whole number >= 1"),
    "outlier lines": (
        {"outlier_lines": [1]},
        "field outlier_lines[0]: expected a whole number >= 2",
    ),
    "trace": ({"trace": [{"iteration": 1, "cost": -1}]}, "field trace[0].cost: expected"),
    "adequacy": ({"adequacy": {"p_value": 2}}, "field adequacy.p_value: expected a probab"),
    "noise": ({"noise": {"sigma_position": -1, "sigma_rotation": 1e-4}}, "noise"),
    "frame": ({"frame": "tracker"}, "field frame: tracker, but there is no field base_in_tr"),
    "frame word": ({"frame": "world"}, "field frame: expected base or tracker"),
    "marker alone": (
        {"marker_in_platform": {"position": [0, 0, 0], "quaternion": [1, 0, 0, 0]}},
        "field marker_in_platform: given without field base_in_tracker",
    ),
    "tracker pose": (
        {"frame": "tracker", "base_in_tracker": {"position": [0, 0], "quaternion": [1, 0, 0, 0]}},
        "field base_in_tracker.position: expected 3 finite numbers",
    ),
    "target std alone": ({"target_std": [[0, 0, 0]]}, "target_std: given without field targets"),
    "target std rows": (
        {"targets": [[0, 0, 0]], "target_std": [[0, 0, 0], [0, 0, 0]]},
        "target_std: expected 1 entries, got 2",
    ),
    "targets": ({"targets": [[0, 0]]}, "field targets[0]: expected 3 entries"),
    "registration": ({"registration": {"geometry_allowance": 0.5}}, "geometry_allowance: exp"),
}


@pytest.mark.parametrize("command", ["validate", "validate-tracker", "register"])
@pytest.mark.parametrize("case", sorted(EDITS))
def test_a_hand_edited_result_is_refused_naming_the_field(
    folder: Path, case: str, command: str
) -> None:
    edit, message = EDITS[case]
    data = {**_result(folder), **edit}
    if edit.get("model", 0) is None:
        del data["model"]
        message = "parameter_std: needs field model"
    bad = folder / "bad.json"
    bad.write_text(json.dumps(data))
    before = snapshot(folder)
    argv = ["calib", command.split("-")[0], "--geometry", str(bad)]
    argv += ["--measurements", str(folder / "m.csv")]
    if command == "validate-tracker":
        argv += ["--frame", "tracker"]
    if command == "register":
        argv += ["--out", str(folder / "out.json")]
    one_error_line(*run(argv), f"{bad}: ", message)
    assert snapshot(folder) == before


def test_the_check_is_the_geometry_readers(folder: Path) -> None:
    # Any command reading a geometry file (a result as the next nominal) checks it.
    bad = folder / "bad_nominal.json"
    bad.write_text(json.dumps({**_result(folder), "parameter_std": [1e308] * 42}))
    argv = ["calib", "identify", "--nominal", str(bad), "--measurements", str(folder / "m.csv")]
    one_error_line(*run([*argv, "--out", str(folder / "x.json")]), "parameter_std[0]")
    one_error_line(*run(["mjcf", "export", "--out", str(folder / "x"), "--design", str(bad)]))
    with pytest.raises(InputError, match="parameter_std: needs field model"):
        check_result({"parameter_std": [0.0] * 36}, "f.json")
    assert not (folder / "x").exists() and not (folder / "x.json").exists()


def test_the_readers_of_the_std_check_too(folder: Path) -> None:
    # geometry_variances squares the std: the check is its own, not only the CLI's.
    data = {**_result(folder), "parameter_std": [1e308] * 42}
    with pytest.raises(InputError, match=r"r.json: field parameter_std\[0\]: 1e\+308"):
        geometry_variances(data, "r.json")
    model, var, tvar = geometry_variances(_result(folder), "r.json") or (0, None, None)
    assert model == 42 and var is not None and var.shape == (42,) and tvar is None
