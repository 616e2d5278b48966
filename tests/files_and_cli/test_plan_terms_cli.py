"""`calib plan --terms`: the plan CSV's term columns, the report, and bad input (one
`error:` line naming the option or the file and field, exit 2, nothing written, inputs
unchanged)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import calib
from calib.files.design_json import design_to_dict
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.observations.poses import read_csv
from tests.cli_driver import one_error_line, run, snapshot
from tests.terms_data import SETTINGS

PLAN = ["calib", "plan", "--nominal", "n.json", "--poses", "24", "--model", "48",
        "--translation", "0.08", "--candidates", "600", "--random-sets", "40",
        "--restarts", "2"]  # fmt: skip


@pytest.fixture()
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """n.json (nominal with the load), plain.json (without), in the working folder."""
    monkeypatch.chdir(tmp_path)
    design = default_design()
    (tmp_path / "n.json").write_text(json.dumps({**design_to_dict(design), **SETTINGS.to_dict()}))
    (tmp_path / "plain.json").write_text(json.dumps(design_to_dict(design)))
    return tmp_path


def test_plan_with_backlash_and_payload_levels_writes_directions_and_masses(
    folder: Path,
) -> None:
    code, out, err = run(
        [*PLAN, "--terms", "compliance,backlash", "--payload-levels", "0,0.5,1", "--out", "p.csv"]
    )
    assert code == 0, err
    m = read_csv(folder / "p.csv")
    cov = m.covariates
    assert cov is not None and cov.direction is not None and cov.mass is not None
    assert cov.temperature is None
    design = default_design()
    p0, R0 = home_pose(design)
    home = inverse_kinematics(design, p0[None], R0[None])
    step = np.diff(np.vstack([home, m.encoders]), axis=0)
    np.testing.assert_array_equal(cov.direction, np.where(step >= 0, 1.0, -1.0))
    assert np.all(np.any(cov.direction > 0, 0)) and np.all(np.any(cov.direction < 0, 0))
    assert np.all(np.diff(cov.mass) >= 0) and set(cov.mass) <= {0.0, 100.0, 200.0}
    meta = json.loads((folder / "p.meta.json").read_text())["plan"]["terms"]
    assert meta["terms"] == ["backlash", "compliance"] and meta["one_sided_legs"] == []
    assert meta["figures"]["backlash"] > 0 and meta["figures"]["compliance"] > 0
    for needle in ("backlash h std rms [um]", "compliance c std rms [um/kN]",
                   "to realise dir1..dir6", "thermal not planned", "mass column"):  # fmt: skip
        assert needle in out, needle


CASES = {
    "thermal": (["--terms", "thermal,backlash"], ["--terms thermal", "not known before"]),
    "no load": (["--nominal", "plain.json", "--terms", "compliance"], ["plain.json", '"load"']),
    "unknown term": (["--terms", "friction"], ["friction", "backlash"]),
    "levels alone": (["--payload-levels", "0,1"], ["--payload-levels", "--terms compliance"]),
    "levels for backlash": (
        ["--terms", "backlash", "--payload-levels", "0,1"],
        ["--payload-levels", "compliance"],
    ),
    "negative level": (
        ["--terms", "compliance", "--payload-levels", "0,-1"],
        ["--payload-levels", "-1"],
    ),
    "repeated level": (
        ["--terms", "compliance", "--payload-levels", "0.5,0.5"],
        ["--payload-levels", "repeat"],
    ),
    "zero levels": (
        ["--terms", "compliance", "--payload-levels", "0"],
        ["--payload-levels", "level > 0"],
    ),
    "too few poses": (
        ["--terms", "backlash,compliance", "--poses", "9"],
        ["poses: 9 poses", "60 parameters", "at least 10 poses"],
    ),
    "word level": (["--terms", "compliance", "--payload-levels", "0,half"], ["--payload-levels"]),
    "zero move": (["--terms", "backlash", "--min-move", "0"], ["--min-move"]),
    "points": (["--terms", "backlash", "--tracker", "points"], ["--terms", "pose tracker"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_term_options_are_one_error_line(folder: Path, case: str) -> None:
    extra, needles = CASES[case]
    before = snapshot(folder)
    argv = [*PLAN, "--out", "p.csv"]
    for option in ("--nominal", "--poses"):  # the case's value replaces the default one
        if option in extra:
            k = argv.index(option)
            del argv[k : k + 2]
    argv += extra
    one_error_line(*run(argv), *needles)
    assert snapshot(folder) == before


def test_evaluating_the_plan_with_its_columns_gives_the_plan_figures(folder: Path) -> None:
    argv = [*PLAN, "--terms", "backlash,compliance", "--payload-levels", "0,1", "--out", "p.csv"]
    code, _, err = run(argv)
    assert code == 0, err
    meta = json.loads((folder / "p.meta.json").read_text())["plan"]
    code, out, err = run(
        ["calib", "plan", "--nominal", "n.json", "--model", "48", "--translation", "0.08",
         "--evaluate", "p.csv", "--terms", "backlash,compliance", "--random-sets", "20"]
    )  # fmt: skip
    assert code == 0, err
    assert "approach directions from its dir1..dir6 columns" in out
    line = [x for x in out.splitlines() if x.startswith("   24  this set")][-1]  # term table
    planned = meta["terms"]["figures"]
    # The table's cells are 4 significant digits of um and um/kN.
    expected = [f"{planned['backlash'] * 1e6:.4g}", f"{planned['compliance'] * 1e9:.4g}"]
    assert line.split()[-2:] == expected, (line, expected)
    # Without the dir columns the row order gives the same directions: the plan's.
    text = (folder / "p.csv").read_text().splitlines()
    head = text[0].split(",")
    keep = [k for k, c in enumerate(head) if not c.startswith("dir")]
    (folder / "q.csv").write_text(
        "\n".join(",".join(row.split(",")[k] for k in keep) for row in text) + "\n"
    )
    code, out2, err = run(
        ["calib", "plan", "--nominal", "n.json", "--model", "48", "--translation", "0.08",
         "--evaluate", "q.csv", "--terms", "backlash,compliance", "--random-sets", "20"]
    )  # fmt: skip
    assert code == 0, err
    assert "its encoders' moves in row order" in out2
    line2 = [x for x in out2.splitlines() if x.startswith("   24  this set")][-1]
    assert line2.split()[-2:] == expected


def test_a_bad_load_in_the_nominal_names_the_field(folder: Path) -> None:
    data = json.loads((folder / "n.json").read_text())
    data["load"]["mass"] = -5.0
    (folder / "bad.json").write_text(json.dumps(data))
    before = snapshot(folder)
    argv = [*PLAN, "--out", "p.csv", "--terms", "compliance"]
    argv[argv.index("n.json")] = "bad.json"
    one_error_line(*run(argv), "bad.json", "load.mass")
    assert snapshot(folder) == before


def test_the_api_plans_the_same_rows_as_the_command(folder: Path) -> None:
    code, _, err = run([*PLAN, "--terms", "backlash", "--out", "cli.csv"])
    assert code == 0, err
    planned = calib.plan(
        calib.read_design(folder / "n.json"), 24, model=48, translation=0.08, candidates=600,
        random_sets=40, restarts=2, terms="backlash",
    )  # fmt: skip
    planned.to_csv(folder / "api.csv")
    assert (folder / "api.csv").read_bytes() == (folder / "cli.csv").read_bytes()
    part = planned.plans[0].terms
    assert part is not None and part.directions is not None
    with pytest.raises(calib.InputError, match="thermal"):
        calib.plan(calib.read_design(folder / "n.json"), 24, terms="thermal")
