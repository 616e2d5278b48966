"""`calib plan` on PUS and RSS nominals: the plan CSV, --evaluate and bad input."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from calib.cli.plan import main
from calib.files.chain_json import write_chain_design
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign, default_pus_design
from calib.mechanism.chains.rss_design import RssDesign, rss_design
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import read_csv

DESIGNS: dict[str, Callable[[], PusDesign | RssDesign]] = {
    "pus": default_pus_design,
    "rss": rss_design,
}
SMALL = ["--candidates", "300", "--random-sets", "20", "--restarts", "2", "--seed", "3"]


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(["plan", *argv], out, err)
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("kind", sorted(DESIGNS))
def test_plan_writes_poses_and_the_nominal_actuator_commands(kind: str, tmp_path: Path) -> None:
    design = DESIGNS[kind]()
    nominal = tmp_path / "nominal.json"
    write_chain_design(design, nominal)
    plan = tmp_path / "plan.csv"
    code, out, err = _run(["--nominal", str(nominal), "--poses", "15", "--out", str(plan), *SMALL])
    assert code == 0, err
    m = read_csv(plan)
    assert m.positions.shape == (15, 3)
    chains = chains_of(design)
    q = chains.inverse_kinematics(m.positions, quat_to_matrix(m.quaternions))
    np.testing.assert_allclose(m.encoders, q, rtol=0, atol=1e-12)
    assert f"q in {'m' if kind == 'pus' else 'rad'}" in out
    # The planned set scores itself when evaluated, and beats the random sets' median.
    code, text, err = _run(["--nominal", str(nominal), "--evaluate", str(plan), *SMALL])
    assert code == 0, err
    planned = float(out.split("D criterion ")[1].split()[0])
    evaluated = float(text.split("D criterion ")[1].split()[0])
    median = float(text.split("median ")[1].split(",")[0])
    assert evaluated == pytest.approx(planned, rel=1e-3)  # both printed to 4 digits
    assert evaluated < median


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--model", "54"], "error: model: 54 does not fit the nominal's architecture RSS"),
        (["--poses", "5"], "error: --poses 5: needs 11 to 300 poses (model 66"),
        (["--frame", "tracker"], "error: --frame tracker, --criterion a and --terms: not planned"),
        (["--tracker", "points"], "error: --tracker points: a PUS or RSS nominal plans for a"),
    ],
)
def test_bad_options_are_one_line_errors_writing_nothing(
    extra: list[str], message: str, tmp_path: Path
) -> None:
    nominal = tmp_path / "rss.json"
    write_chain_design(rss_design(), nominal)
    plan = tmp_path / "plan.csv"
    argv = ["--nominal", str(nominal), "--out", str(plan), *SMALL, *extra]
    if "--poses" not in extra:
        argv += ["--poses", "15"]
    code, out, err = _run(argv)
    assert code == 2
    assert err.startswith(message) and err.count("\n") == 1, err
    assert out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rss.json"]
