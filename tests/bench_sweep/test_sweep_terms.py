"""`bench sweep --terms`: GLS with thermal growth and backlash against the extended bound."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from bench.cli import main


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


def test_a_sweep_without_terms_keeps_its_columns(tmp_path: Path) -> None:
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(tmp_path), "--noise-pos", "1e-5", "--trials", "4"]
    args += ["--poses", "20", "--executor", "serial", "--simulator", "analytic"]
    assert main(args, stdout, stderr) == 0, stderr.getvalue()
    (row, *_) = json.loads((tmp_path / "sweep.json").read_text())["rows"]
    assert not any(k.startswith(("thermal", "backlash")) for k in row)
    assert "thermal" not in (tmp_path / "sweep.csv").read_text()
    assert "terms" not in json.loads((tmp_path / "sweep.json").read_text())["config"]
