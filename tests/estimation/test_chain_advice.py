"""What the one procedure tells the user about PUS and RSS data that do not fit the model:
the per-chain actuator trend (a missing drive scale, calib.statistics.actuator_trends)
and the unmodelled-term tests (thermal drift, backlash) through the chain's dr/dq; both
silent on clean data, in the base and the tracker frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import calib
from calib.estimation.chain_model import ChainEstimate, ChainObservations
from calib.estimation.core import identify
from calib.estimation.paper import SolverOptions
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode
from tests.chain_sets import HIDDEN_FRAMES, in_tracker_frame, noisy_measurements, perturbed

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)
GIVEN = calib.Noise(1e-5, 5e-5, 1e-6)


@pytest.mark.parametrize(
    ("nominal", "sigma"),
    [(PusChains(default_pus_design(), 54), 2e-6), (RssChains(rss_design()), 2e-7)],
)
def test_actuator_trend_t_is_student_on_clean_data(nominal: ChainSet, sigma: float) -> None:
    """Machines without drive errors, fitted by GLS: each chain's t is Student-t on
    N - p - 1 (~ N(0, 1) at 360 residuals), so the mean t^2 over 30 trials x 6 chains is
    1 (std ~0.11 for independent chains: 0.6..1.4 is ~3.7 std), and none is named at the
    procedure's 1e-3. At sigma where the first-order theory holds (as the Monte Carlo of
    the std)."""
    noise = PoseNoise(sigma, 5 * sigma, 0.1 * sigma)
    true = perturbed(nominal, 3)
    t = []
    for k in range(30):
        m = noisy_measurements(true, 60, noise, np.random.default_rng([21, k]))
        obs = ChainObservations(nominal, m, noise)
        result = identify(obs, SolverOptions())
        at = ChainEstimate(chains_of(result.design, nominal.model))
        tests = obs.actuator_tests(at)
        assert len(tests) == 6  # no drive scale in these models: every chain tested
        t += [test.t for test in tests]
        assert obs.trends(at, 1e-3) == ()
    assert 0.6 < float(np.mean(np.square(t))) < 1.4, np.mean(np.square(t))


def test_a_chain_whose_model_holds_its_scale_is_not_tested() -> None:
    """PUS model 60 identifies the drive scales: the scale columns lie in the model's span."""
    nominal = PusChains(default_pus_design(), 60)
    m = noisy_measurements(perturbed(nominal, 3), 60, NOISE, np.random.default_rng(5))
    obs = ChainObservations(nominal, m, NOISE)
    result = identify(obs, SolverOptions())
    assert obs.actuator_tests(ChainEstimate(chains_of(result.design, 60))) == []


def _drive_scaled(true: PusChains, scale: float, frame: str, seed: int) -> Measurements:
    """A PUS campaign whose drives run 1 + scale (alternating sign per leg) of the model's."""
    scaled = PusChains(
        dataclasses.replace(
            true.design, scales=1.0 + scale * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
        ),
        60,
    )
    m = noisy_measurements(scaled, 80, NOISE, np.random.default_rng(seed))
    return in_tracker_frame(m, HIDDEN_FRAMES) if frame == "tracker" else m


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_a_missing_drive_scale_is_named_by_the_trend_test(frame: str) -> None:
    """1 % drive-scale errors fitted by model 54: the trend test names chains with a
    drive scale error and asks for model 60 (at 0.5 % it names two, |t| ~ 4); model 60
    fits them, and data without the error name none."""
    true = perturbed(PusChains(default_pus_design(), 54), 3)
    design = default_pus_design()
    for scale, named in ((1e-2, True), (0.0, False)):
        m = _drive_scaled(true, scale, frame, 8)  # type: ignore[arg-type]
        found = calib.identify(design, m, model=54, frame=frame, noise=GIVEN)
        trend = [w.message for w in found.warnings if w.code is WarningCode.MODEL_ERROR]
        assert bool(trend) == named, trend
        if named:
            assert "a drive scale error (try --model 60)" in trend[0], trend
    fitted = calib.identify(design, m, model=60, frame=frame, noise=GIVEN)
    assert not any(w.code is WarningCode.MODEL_ERROR for w in fitted.warnings)


def _with_reading_error(m: Measurements, term: str, size: float) -> Measurements:
    """The actuators read with an unmodelled error of `size` [m or rad] per leg: a drift
    along the campaign (thermal) or an offset by each leg's direction of motion from the
    previous row (backlash), different on every leg."""
    n, legs = len(m), np.linspace(0.5, 1.0, 6) * np.array([1, -1, 1, -1, 1, -1])
    if term == "thermal":
        z = np.linspace(-0.5, 0.5, n)[:, None] * np.ones(6)
    else:
        step = np.diff(m.encoders, axis=0)
        z = np.where(np.vstack([step[:1], step]) >= 0, 0.5, -0.5)
    return dataclasses.replace(m, encoders=m.encoders + size * legs * z)


@pytest.mark.parametrize(
    ("kind", "model", "size"),
    [("pus", 60, 60e-6), ("rss", 66, 6e-4)],
)
@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_unmodelled_terms_are_named_on_chains(
    kind: str, model: int, size: float, frame: str
) -> None:
    """A reading drift or a backlash of a few noise std on the actuators: the term test
    names that term (and only it) through the chain's dr/dq; clean data name none."""
    design = default_pus_design() if kind == "pus" else rss_design()
    true = perturbed(chains_of(design, model), 4)
    clean = noisy_measurements(true, 80, NOISE, np.random.default_rng([31, model]))
    for term in ("thermal", "backlash", None):
        m = clean if term is None else _with_reading_error(clean, term, size)
        if frame == "tracker":
            m = in_tracker_frame(m, HIDDEN_FRAMES)
        found = calib.identify(design, m, model=model, frame=frame, noise=GIVEN)
        named = [w.message for w in found.warnings if w.code is WarningCode.MISSING_TERM]
        if term is None:
            assert named == [], named
        else:
            assert len(named) == 1 and f"a {term} term is likely missing" in named[0], named
