"""The bench's hidden thermal growth and backlash: realised on the slides in MuJoCo,
recorded as a real campaign would (temp, dir1..dir6), identified with --terms."""

from __future__ import annotations

import numpy as np
import pytest

from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from bench.run.result import RunResult
from bench.run.terms import term_seeds
from calib.errors import CalibError, InputError
from calib.observations.poses import Measurements


@pytest.fixture(scope="module")
def noise_free() -> RunResult:
    config = RunConfig(
        seed=3, poses=40, validation=3, noise_pos=0.0, noise_rot=0.0, model=48,
        terms="thermal,backlash", recording=None, thermal=10e-6, temperature_drift=4.0,
        backlash=20e-6,
    )  # fmt: skip
    return run_experiment(config)


def test_noise_free_terms_come_back_from_the_simulated_machine(noise_free: RunResult) -> None:
    m = noise_free.measurements
    assert isinstance(m, Measurements)
    assert m.covariates is not None and m.covariates.temperature is not None
    # The warm-up is recorded: 20 deg C at the first pose, 24 at the last.
    assert m.covariates.temperature[0, 0] == 20.0
    assert abs(m.covariates.temperature[-1, 0] - 24.0) <= 1e-12
    config = noise_free.config
    hidden = config.hidden_terms.draw(np.random.default_rng(term_seeds(config.seed)[0]))
    found = noise_free.identification.terms
    assert found is not None and found.terms == ("thermal", "backlash")
    for term in found.terms:
        # The settled MuJoCo legs close to ~1e-12 m (gravity off): the coefficients come
        # back to that over their covariates' spread (4 K, 2); measured 4e-15 m/K, 2e-14 m.
        unit = 1e-12 / (4.0 if term == "thermal" else 2.0)
        err = np.max(np.abs(found.values[term] - hidden[term]))
        assert err <= 100 * unit, (term, err)
    assert "non-geometric terms (hidden vs identified)" in noise_free.table
    # The summary JSON carries them too (every figure of the table): SI, per leg.
    summary = noise_free.summary()["figures"]["terms"]
    for term in found.terms:
        assert summary[term]["hidden"] == hidden[term].tolist()
        assert summary[term]["identified"] == found.values[term].tolist()
    # The geometry: noise-free, every term modelled, <= 1e-8 m after calibration.
    assert noise_free.parameters.stats()["after"][0] <= 1e-8


def test_the_bench_refuses_what_it_cannot_realise() -> None:
    with pytest.raises(InputError, match="--terms compliance: the bench needs --payload"):
        RunConfig(terms="compliance", recording=None)
    with pytest.raises(InputError, match="--thermal: must be a number >= 0"):
        RunConfig(thermal=-1.0, recording=None)


def test_thermal_without_a_warm_up_is_refused_naming_the_column() -> None:
    config = RunConfig(
        seed=4, poses=20, validation=1, model=42, thermal=10e-6, terms="thermal",
        recording=None,
    )  # fmt: skip
    with pytest.raises(CalibError, match="column temp does not vary"):
        run_experiment(config)


def test_unmodelled_bench_terms_are_named_and_a_clean_run_names_none() -> None:
    """Noisy runs (10 um, 50 urad, 1 um): the hidden backlash unmodelled is named from
    the dir columns; a run without hidden terms names no term."""
    config = RunConfig(
        seed=5, poses=80, validation=1, model=48, backlash=30e-6, recording=None
    )  # fmt: skip
    warnings = " ".join(w.message for w in run_experiment(config).identification.warnings)
    assert "try --terms backlash" in warnings
    clean = RunConfig(seed=5, poses=80, validation=1, model=48, recording=None)
    codes = [w.code.value for w in run_experiment(clean).identification.warnings]
    assert "missing_term" not in codes


def test_noisy_bench_terms_are_within_their_std() -> None:
    """With the default tracker noise and a noisy temperature sensor the identified terms
    sit within 4.5 of their parameter_std of the truth (12 coefficients: a 4.5-sigma
    excursion of any has probability 1e-4)."""
    config = RunConfig(
        seed=6, poses=120, validation=1, model=48, terms="thermal,backlash", thermal=10e-6,
        temperature_drift=4.0, noise_temp=0.01, backlash=20e-6, recording=None,
    )  # fmt: skip
    result = run_experiment(config).identification
    hidden = config.hidden_terms.draw(np.random.default_rng(term_seeds(config.seed)[0]))
    assert result.terms is not None
    got = result.terms.vector()
    want = np.concatenate([hidden[t] for t in result.terms.terms])
    z = (got - want) / result.parameter_std[48:]
    assert np.max(np.abs(z)) <= 4.5, z
