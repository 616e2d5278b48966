"""Calibrated loaded, run empty: `calib validate` on a held-out empty campaign of the same
loaded machine shows what modelling the compliance gains (the README's rehearsal)."""

from __future__ import annotations

from pathlib import Path

import pytest

import calib
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment


def _run(out: Path, **kwargs: object) -> Path:
    """A noisy (10 um, 50 urad) run of the 200 kg machine on 1e7 N/m springs; its files'
    stem."""
    config = RunConfig(
        model=48, poses=60, validation=2, payload=200.0, leg_stiffness=1e7,
        recording=out / "run.rrd", **kwargs,  # type: ignore[arg-type]
    )  # fmt: skip
    run_experiment(config)
    return out / "run"


@pytest.mark.slow
def test_modelling_the_compliance_predicts_the_empty_machine(tmp_path: Path) -> None:
    loaded = _run(tmp_path / "loaded", payload_levels=(0.5, 1.0))
    terms = _run(tmp_path / "terms", payload_levels=(0.5, 1.0), terms="compliance")
    empty = _run(tmp_path / "empty", payload_levels=(0.0,), pose_seed=1)
    held = calib.read_measurements(str(empty) + ".csv")
    nominal = calib.read_design(str(empty) + ".nominal.json")
    without = calib.validate(calib.read_result(str(loaded) + ".result.json"), held, nominal)
    modelled = calib.validate(calib.read_result(str(terms) + ".result.json"), held, nominal)
    # The geometry fitted under load absorbed the legs' deflection: the empty machine's
    # residuals fail the noise model (measured 1.41x, p = 5e-29); modelled, they pass
    # (1.08x, p = 0.012) and the platform's height is predicted better (24 -> 14 um).
    off, fit = without.content, modelled.content
    assert not off["adequacy"]["passed"] and off["adequacy"]["p_value"] < 1e-6
    assert fit["adequacy"]["passed"]
    assert fit["after"]["pose_rms"]["z"] < 0.7 * off["after"]["pose_rms"]["z"]
