"""PUS / RSS campaigns the identification refuses or warns about, each in one line: a
model of another architecture, what chains do not take yet, actuators in the wrong unit
or swapped columns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import calib
from calib.cli.main import main as calib_main
from calib.errors import InputError
from calib.mechanism.design import default_design
from calib.observations.poses import Measurements, read_csv, write_csv
from tests.chain_campaigns import measure_chain, run_main


@pytest.mark.parametrize(("kind", "model"), [("pus", 66), ("rss", 54), ("rss", 48)])
def test_a_model_of_another_architecture_is_one_line_naming_both(
    kind: str, model: int, tmp_path: Path
) -> None:
    csv = measure_chain(tmp_path, kind)
    out = tmp_path / "r.json"
    nominal = str(tmp_path / "m.nominal.json")
    code, text, err = run_main(
        calib_main, "identify", "--nominal", nominal, "--measurements", str(csv),
        "--out", str(out), "--model", str(model),
    )  # fmt: skip
    assert code == 2 and not out.exists() and not text
    assert err.count("\n") == 1
    assert err.startswith(f"error: model: {model} does not fit the nominal's architecture")
    assert kind.upper() in err and nominal in err


def test_a_chain_model_on_a_ups_nominal_is_refused(tmp_path: Path) -> None:
    data = Measurements(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 6)))
    with pytest.raises(InputError, match="model: 60 does not fit the nominal's architecture UPS"):
        calib.identify(default_design(), data, model=60)


def test_plan_names_what_the_architecture_does_not_take_yet(tmp_path: Path) -> None:
    measure_chain(tmp_path, "rss")
    nominal = calib.read_design(tmp_path / "m.nominal.json")
    with pytest.raises(InputError, match="--terms: not planned for the RSS nominal yet"):
        calib.plan(nominal, 20, terms="backlash")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--method", "paper", "--frame", "tracker"),
         "error: method: paper on a PUS machine takes poses in the base frame"),
        (("--terms", "compliance"), "error: --terms compliance on a PUS machine: not "
         "supported (the chain model gives no leg forces)"),
        (("--terms", "backlash", "--method", "paper"),
         "error: method: paper does not take --terms on a PUS machine"),
        (("--terms", "thermal"), "--terms thermal needs a column temp"),
    ],
)  # fmt: skip
def test_what_chains_do_not_take_yet_is_one_line(
    extra: tuple[str, ...], message: str, tmp_path: Path
) -> None:
    csv = measure_chain(tmp_path, "pus")
    out = tmp_path / "r.json"
    code, text, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "m.nominal.json"),
        "--measurements", str(csv), "--out", str(out), "--model", "54", *extra,
    )  # fmt: skip
    assert code == 2 and not out.exists() and not text
    assert err.count("\n") == 1 and message in err, err


def _rewrite_actuators(csv: Path, out: Path, change: str) -> None:
    m = read_csv(csv)
    q = m.encoders.copy()
    if change == "degrees":
        q = np.degrees(q)
    elif change == "millimetres":
        q = 1e3 * q
    else:  # q1 and q2 swapped
        q[:, [0, 1]] = q[:, [1, 0]]
    write_csv(Measurements(m.positions, m.quaternions, q, m.metadata), out)


@pytest.mark.parametrize(("kind", "change"), [("rss", "degrees"), ("pus", "millimetres")])
def test_actuators_in_the_wrong_unit_are_one_line_naming_the_unit(
    kind: str, change: str, tmp_path: Path
) -> None:
    csv = measure_chain(tmp_path, kind)
    _rewrite_actuators(csv, tmp_path / "bad.csv", change)
    out = tmp_path / "r.json"
    code, text, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "m.nominal.json"),
        "--measurements", str(tmp_path / "bad.csv"), "--out", str(out), "--model",
        "66" if kind == "rss" else "54",
    )  # fmt: skip
    assert code == 2 and not out.exists() and not text
    unit = "rad" if kind == "rss" else "m"
    assert err.startswith(f"error: {tmp_path / 'bad.csv'}: line ") and err.count("\n") == 1
    assert f"actuators in {unit}?" in err, err


def test_swapped_actuator_columns_are_named(tmp_path: Path) -> None:
    """Swapped columns fit exactly (the chains are relabelled): the warning names them."""
    csv = measure_chain(tmp_path, "pus")
    _rewrite_actuators(csv, tmp_path / "swap.csv", "swap")
    result = calib.identify(
        calib.read_design(tmp_path / "m.nominal.json"),
        calib.read_measurements(tmp_path / "swap.csv"), model=54,
    )  # fmt: skip
    texts = [w.message for w in result.warnings]
    assert any("q1 behaves as leg 2's, q2 behaves as leg 1's" in t for t in texts), texts
