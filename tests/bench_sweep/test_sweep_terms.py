"""`bench sweep --terms`: GLS with thermal growth and backlash against the extended bound."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from bench.cli import main
from bench.sweep.config import SweepConfig
from bench.sweep.executors import SerialExecutor
from bench.sweep.experiment import run_sweep


@pytest.mark.parametrize("simulator", ["analytic", "mujoco"])
def test_terms_reach_the_extended_bound(tmp_path: Path, simulator: str) -> None:
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(tmp_path), "--noise-pos", "1e-5", "--trials", "100"]
    args += ["--poses", "60", "--model", "48", "--executor", "serial"]
    args += ["--simulator", simulator, "--thermal", "10e-6", "--temperature-drift", "4"]
    args += ["--backlash", "20e-6", "--terms", "thermal,backlash"]
    code = main(args, stdout, stderr)
    assert code == 0, stderr.getvalue()
    (row,) = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    assert row["estimator"] == "gls"
    # 100 trials x 6 coefficients: the ratio and z RMS are 1 to ~+-0.03 each (a 5-sigma
    # band 0.85..1.15 for the ratio, correlated coefficients widen it).
    for term in ("thermal", "backlash"):
        assert 0.85 <= row[f"{term}_ratio"] <= 1.15, (term, row)
        assert 0.85 <= row[f"{term}_z_rms"] <= 1.15, (term, row)
    assert 0.85 <= row["ratio"] <= 1.15
    assert "thermal_rmse" in (tmp_path / "sweep.csv").read_text().splitlines()[0]
    assert "thermal: RMSE" in stdout.getvalue()


def test_compliance_of_a_loaded_machine_reaches_the_extended_bound(tmp_path: Path) -> None:
    """A 200 kg payload cycled over three levels on 1e7 N/m springs (each draw its own
    springs), all three terms modelled and realised in MuJoCo."""
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(tmp_path), "--noise-pos", "1e-5", "--trials", "100"]
    args += ["--poses", "60", "--model", "48", "--executor", "serial"]
    args += ["--thermal", "10e-6", "--temperature-drift", "4", "--backlash", "20e-6"]
    args += ["--payload", "200", "--leg-stiffness", "1e7", "--payload-levels", "0,0.5,1"]
    args += ["--terms", "thermal,backlash,compliance"]
    code = main(args, stdout, stderr)
    assert code == 0, stderr.getvalue()
    (row,) = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    # The same 5-sigma band as above: 100 trials x 6 coefficients per term.
    for term in ("thermal", "backlash", "compliance"):
        assert 0.85 <= row[f"{term}_ratio"] <= 1.15, (term, row)
        assert 0.85 <= row[f"{term}_z_rms"] <= 1.15, (term, row)
    assert 0.85 <= row["ratio"] <= 1.15
    assert "compliance: RMSE" in stdout.getvalue()
    config = json.loads((tmp_path / "sweep.json").read_text())["config"]
    assert config["payload"] == 200.0 and config["payload_levels"] == [0.0, 0.5, 1.0]


def test_a_sweep_without_terms_keeps_its_columns(tmp_path: Path) -> None:
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(tmp_path), "--noise-pos", "1e-5", "--trials", "4"]
    args += ["--poses", "20", "--executor", "serial", "--simulator", "analytic"]
    assert main(args, stdout, stderr) == 0, stderr.getvalue()
    (row, *_) = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    assert not any(k.startswith(("thermal", "backlash")) for k in row)
    assert "thermal" not in (tmp_path / "sweep.csv").read_text()
    config = json.loads((tmp_path / "sweep.json").read_text())["config"]
    assert "terms" not in config and "payload" not in config


def test_a_sweep_with_terms_resumes_from_its_journal(tmp_path: Path) -> None:
    # Its trial records hold theta and the terms' coefficients (6 per term).
    config = SweepConfig(
        sigma_positions=(1e-5,), trials=4, poses=(30,), simulator="analytic", model=48,
        thermal=10e-6, temperature_drift=4, terms="thermal",
    )  # fmt: skip
    first = run_sweep(config, tmp_path, SerialExecutor(), chunk=1, stop_after=2)
    assert first.rows is None and first.ran == 2
    again = run_sweep(config, tmp_path, SerialExecutor(), chunk=1)
    assert (again.resumed, again.ran) == (2, 2) and again.rows is not None
    assert again.rows[0].thermal_rmse is not None
