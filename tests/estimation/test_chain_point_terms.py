"""Thermal and backlash terms on point data of PUS and RSS machines (`calib identify
--terms` on a point CSV of model 54/60/66): the terms are additive actuator offsets (m or
rad per K, per approach direction) through the chain point model's dy/dq; noise-free
campaigns give back every parameter and coefficient in both frames, a Monte Carlo of the
coefficients agrees with their reported std, validate and register apply them to
held-out points, and compliance is refused by name."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from scipy.stats import chi2, kstest

import calib
from calib.cli.main import main as calib_main
from calib.estimation.chain_point_procedure import ChainPointCampaign, identify_chain_points
from calib.estimation.noise_source import NoiseChoice
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.frames import Transform
from calib.mechanism.terms import Covariates, TermSettings
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from calib.statistics.actuator_trends import NEGLIGIBLE_EFFECT
from calib.statistics.term_tests import missing_terms, term_tests
from calib.warning_records import WarningCode
from tests.chain_campaigns import run_main
from tests.chain_point_data import (
    NOMINALS,
    identify_files,
    measure,
    reflectors,
    tracker_at,
    truth_in_gauge,
    write_campaign,
)
from tests.chain_sets import chain_poses, perturbed

Array = np.ndarray
# Per leg, of the size a PUS carriage (m) or an RSS motor (rad, over a ~0.1 m crank) shows:
# 5-15 um/K and 5-30 um of backlash.
UNIT = {"pus": 1.0, "rss": 10.0}


def _terms(kind: str, rng: np.random.Generator) -> tuple[Array, Array]:
    """Hidden thermal [m or rad per K] and backlash [m or rad] coefficients per leg."""
    u = UNIT[kind]
    return rng.uniform(5e-6, 15e-6, 6) * u, rng.uniform(5e-6, 30e-6, 6) * u


def _campaign(
    truth: ChainSet,
    c: Array,
    tb: Transform,
    terms: tuple[Array, Array],
    n: int,
    rng: np.random.Generator,
    noise: PointNoise | None = None,
) -> PointMeasurements:
    """n poses in the stroke; readings q with q + c_T (T - 20) + c_b d = IK_true (a 4 K
    warm-up along the rows, random approach directions), the reflectors c (k, 3) seen
    from tb; with `noise`, Gaussian point and actuator noise."""
    thermal, backlash = terms
    p, R = chain_poses(truth, n, rng)
    T = np.repeat((20.0 + 4.0 * (1.0 - np.exp(-np.arange(n) / (n / 3))))[:, None], 6, 1)
    d = rng.choice([-1.0, 1.0], (n, 6))
    q = truth.inverse_kinematics(p, R) - thermal * (T - 20.0) - backlash * d
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    if noise is not None:
        y = y + rng.normal(0.0, noise.sigma_point, y.shape)
        q = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return PointMeasurements(y, q, covariates=Covariates(T, d))


@pytest.mark.parametrize(
    ("kind", "model", "frame", "k"),
    [
        ("pus", 54, "base", 1),
        ("pus", 60, "tracker", 3),
        ("rss", 66, "base", 2),
        ("rss", 66, "tracker", 3),
    ],
)
def test_noise_free_terms_come_back_and_validate_applies_them(
    kind: str, model: int, frame: str, k: int, tmp_path: Path
) -> None:
    """Through the command line, from the files: every coefficient, chain parameter (in
    the gauge) and target back to the noise-free floor (round-off times the condition
    number, ~1e-12; 1e-10 m or rad leaves a margin; the coefficients are a few 1e-5 and
    their floor is 1e-12 of the unit); validate and register on held-out points of the
    same machine apply the terms (round-off), where without them the points miss."""
    rng = np.random.default_rng([13, model, k])
    nominal = NOMINALS[(kind, model)]
    truth = perturbed(nominal, 7)
    tracker = frame == "tracker"
    c, tb = reflectors(nominal, k, rng), tracker_at(tracker)
    terms = _terms(kind, rng)
    m = _campaign(truth, c, tb, terms, 50, rng)
    write_campaign(tmp_path, nominal, c + rng.normal(0.0, 3e-3, c.shape), m)
    code, text, err = identify_files(tmp_path, model, frame, "--terms", "thermal,backlash")
    assert code == 0, err
    content = json.loads((tmp_path / "result.json").read_text())
    assert content["terms"] == ["thermal", "backlash"]
    unit = UNIT[kind]
    assert np.abs(np.array(content["leg_thermal"]) - terms[0]).max() <= 1e-12 * unit
    assert np.abs(np.array(content["leg_backlash"]) - terms[1]).max() <= 1e-12 * unit
    assert len(content["parameter_std"]) == model + 12
    found = chains_of(calib.read_result(tmp_path / "result.json").design.geometry, model)
    true_g, H = truth_in_gauge(truth, nominal, tracker)
    error = found.theta_in_chart(nominal) - true_g.theta_in_chart(nominal)  # type: ignore[attr-defined]
    assert np.abs(error).max() <= 1e-10
    np.testing.assert_allclose(content["targets"], H.apply(c), rtol=0, atol=1e-10)
    assert "MISSING_TERM" not in text
    # Held-out points at other temperatures and directions, seen from where the tracker is.
    held = _campaign(truth, c, tb, terms, 25, np.random.default_rng([17, model]))
    write_point_csv(held, tmp_path / "held.csv")
    noise = ("--noise-pos", "1e-6", "--noise-enc", "0")
    code, _, err = run_main(
        calib_main, "validate", "--geometry", str(tmp_path / "result.json"),
        "--nominal", str(tmp_path / "nominal.json"), "--measurements",
        str(tmp_path / "held.csv"), "--frame", frame, "--out", str(tmp_path / "v.json"),
        *noise,
    )  # fmt: skip
    assert code == 0, err
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["after"]["point_rms_m"] <= 1e-10, report["after"]
    assert report["before"]["point_rms_m"] >= 1e-4
    if tracker:
        code, _, err = run_main(
            calib_main, "register", "--geometry", str(tmp_path / "result.json"),
            "--measurements", str(tmp_path / "held.csv"), "--out",
            str(tmp_path / "again.json"), *noise,
        )  # fmt: skip
        assert code == 0, err
        again = json.loads((tmp_path / "again.json").read_text())
        assert again["registration"]["point_rms_m"] <= 1e-10, again["registration"]


def test_validate_without_the_terms_misses_where_with_them_it_fits(tmp_path: Path) -> None:
    """The same result with its terms removed: the held-out points miss by the terms'
    size (tens of um), so the terms applied are what makes validate fit."""
    rng = np.random.default_rng(19)
    nominal = NOMINALS[("pus", 54)]
    truth = perturbed(nominal, 7)
    c, tb = reflectors(nominal, 1, rng), tracker_at(False)
    terms = _terms("pus", rng)
    write_campaign(tmp_path, nominal, c, _campaign(truth, c, tb, terms, 50, rng))
    code, _, err = identify_files(tmp_path, 54, "base", "--terms", "thermal,backlash")
    assert code == 0, err
    held = _campaign(truth, c, tb, terms, 25, np.random.default_rng(20))
    result = calib.read_result(tmp_path / "result.json")
    bare = json.loads((tmp_path / "result.json").read_text())
    for key in ("terms", "leg_thermal", "leg_backlash", "temperature_ref"):
        bare.pop(key, None)
    bare["parameter_std"] = bare["parameter_std"][:54]
    (tmp_path / "bare.json").write_text(json.dumps(bare))
    given = calib.Noise(1e-6, None, 0.0)
    with_terms = calib.validate(result, held, noise=given).content["after"]["point_rms_m"]
    without = calib.validate(calib.read_result(tmp_path / "bare.json"), held, noise=given)
    assert with_terms <= 1e-10
    assert without.content["after"]["point_rms_m"] >= 5e-6


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "model", "tracker"), [("pus", 60, False), ("rss", 66, True)])
def test_monte_carlo_term_errors_match_the_reported_std(
    kind: str, model: int, tracker: bool
) -> None:
    """Noisy point campaigns (1 um points; actuators 0.1 um or 1 urad: where the
    first-order theory holds, as the geometry's Monte Carlo): over 20 trials the sum of
    the 12 coefficients' squared z-scores lies in chi-square(240) at 1e-3 two-sided, and
    each coefficient's z RMS in the chi-square(20) band at 1e-3 over the 12 together."""
    noise = PointNoise(1e-6, 0.0, 1e-7 if kind == "pus" else 1e-6)
    nominal = NOMINALS[(kind, model)]
    truth = perturbed(nominal, 3)
    rng = np.random.default_rng([43, model])
    c, tb = reflectors(nominal, 3, rng), tracker_at(tracker)
    terms = _terms(kind, rng)
    want = np.concatenate(terms)
    trials, z = 20, []
    for t in range(trials):
        m = _campaign(truth, c, tb, terms, 50, np.random.default_rng([47, t]), noise)
        result = calib.identify(
            _nominal_with_targets(nominal, c), m, model=model,
            frame="tracker" if tracker else "base",
            noise=calib.Noise(noise.sigma_point, None, noise.sigma_encoder),
            terms="thermal,backlash",
        )  # fmt: skip
        got = result.content
        found = np.concatenate([got["leg_thermal"], got["leg_backlash"]])
        z.append((found - want) / np.array(got["parameter_std"][model:]))
    z2 = np.square(z)
    total = float(z2.sum())
    dof = trials * 12
    assert chi2.ppf(5e-4, dof) <= total <= chi2.ppf(1 - 5e-4, dof), total / dof
    # Each coefficient over the trials, Bonferroni over the 12.
    per = z2.sum(axis=0)
    lo, hi = chi2.ppf(5e-4 / 12, trials), chi2.ppf(1 - 5e-4 / 12, trials)
    assert np.all((per >= lo) & (per <= hi)), per / trials


def _nominal_with_targets(nominal: ChainSet, c: Array) -> calib.Design:
    """The nominal design with its targets, as read_design gives it."""
    return calib.Design(nominal.design, c, "nominal")


@pytest.mark.parametrize(("method", "noise"), [("gls-robust", "given"), ("gls", "estimate")])
def test_every_method_and_noise_source_takes_the_terms_in_the_tracker_frame(
    method: str, noise: Literal["given", "estimate"]
) -> None:
    """gls-robust and `--noise estimate` with the terms on noisy PUS points (10 um, 1 um)
    seen by a tracker in the room: the coefficients within 4.5 of their std (a chance of
    ~1e-4 for 12 normal errors)."""
    sigma = PointNoise(10e-6, 0.0, 1e-6)
    nominal = NOMINALS[("pus", 60)]
    truth = perturbed(nominal, 3)
    rng = np.random.default_rng(53)
    c, tb = reflectors(nominal, 3, rng), tracker_at(True)
    terms = _terms("pus", rng)
    m = _campaign(truth, c, tb, terms, 80, rng, sigma)
    result = calib.identify(
        _nominal_with_targets(nominal, c), m, model=60, frame="tracker", method=method,
        noise="estimate" if noise == "estimate" else calib.Noise(10e-6, None, 1e-6),
        terms="thermal,backlash",
    )  # fmt: skip
    got = result.content
    found = np.concatenate([got["leg_thermal"], got["leg_backlash"]])
    z = (found - np.concatenate(terms)) / np.array(got["parameter_std"][60:])
    assert np.abs(z).max() < 4.5, z
    assert got["noise_origin"] == ("estimated" if noise == "estimate" else "given")
    assert not any(w.code is WarningCode.MISSING_TERM for w in result.warnings)


def _with_reading_error(m: PointMeasurements, term: str, size: float) -> PointMeasurements:
    """The actuators read with an unmodelled error of `size` [m or rad] per leg: a drift
    along the campaign (thermal) or an offset by each leg's direction of motion from the
    previous row (backlash), different on every leg; no covariate columns."""
    n, legs = len(m), np.linspace(0.5, 1.0, 6) * np.array([1, -1, 1, -1, 1, -1])
    if term == "thermal":
        z = np.linspace(-0.5, 0.5, n)[:, None] * np.ones(6)
    else:
        step = np.diff(m.encoders, axis=0)
        z = np.where(np.vstack([step[:1], step]) >= 0, 0.5, -0.5)
    return PointMeasurements(m.points, m.encoders + size * legs * z)


# Point sigma and the unmodelled error per kind: a few point sigmas through the lever
# (RSS at 2 um: at 10 um, 80 poses leave one crank direction undetermined).
ADVICE = {"pus": (10e-6, 30e-6), "rss": (2e-6, 3e-4)}


@pytest.mark.parametrize(("kind", "model"), [("pus", 60), ("rss", 66)])
@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_unmodelled_terms_are_named_on_chain_points(kind: str, model: int, frame: str) -> None:
    """A reading drift or a backlash of a few noise std on the actuators of point data:
    the term test names that term (and only it) through the chain point model's dy/dq;
    clean data name none."""
    sigma, size = ADVICE[kind]
    nominal = NOMINALS[(kind, model)]
    rng = np.random.default_rng([31, model])
    c = reflectors(nominal, 3, rng)
    clean = measure(
        perturbed(nominal, 4), c, tracker_at(frame == "tracker"), 80, rng,
        PointNoise(sigma, 0.0, 1e-6),
    )  # fmt: skip
    for term in ("thermal", "backlash", None):
        m = clean if term is None else _with_reading_error(clean, term, size)
        found = calib.identify(
            _nominal_with_targets(nominal, c), m, model=model, frame=frame,
            noise=calib.Noise(sigma, None, 1e-6),
        )  # fmt: skip
        named = [w.message for w in found.warnings if w.code is WarningCode.MISSING_TERM]
        if term is None:
            assert named == [], named
        else:
            assert len(named) == 1 and f"a {term} term is likely missing" in named[0], named


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "model", "frame"), [("pus", 54, "base"), ("rss", 66, "tracker")])
def test_term_tests_are_uniform_on_clean_chain_points(kind: str, model: int, frame: str) -> None:
    """On clean point data the candidates' p-values (thermal, backlash) are uniform: over
    20 seeded campaigns the 40 of them pass a Kolmogorov-Smirnov test at 1e-3, so the
    procedure's family-wise alpha is the false-alarm rate it states."""
    sigma = ADVICE[kind][0]
    noise = PointNoise(sigma, 0.0, 1e-6)
    nominal = NOMINALS[(kind, model)]
    truth = perturbed(nominal, 4)
    p_values: list[float] = []
    for seed in range(20):
        rng = np.random.default_rng([59, seed])
        c = reflectors(nominal, 3, rng)
        m = measure(truth, c, tracker_at(frame == "tracker"), 60, rng, noise)
        campaign = ChainPointCampaign(nominal.design, c, m, model, noise, "clean", frame)
        result = identify_chain_points(
            nominal.design, c, m, model, "gls", NoiseChoice(noise, "given"), "clean", frame
        )
        tests = term_tests(
            campaign.observations(noise), campaign.estimate_of(result), m.encoders,
            TermSettings(),
        )  # fmt: skip
        assert sorted(t.term for t in tests) == ["backlash", "thermal"]
        p_values += [t.p_value for t in tests]
    assert kstest(p_values, "uniform").pvalue > 1e-3, sorted(p_values)


def test_a_round_off_term_is_not_named() -> None:
    """Noise-free points with a reading drift of 1e-12 m weighted by a 10 um tracker: the
    F test finds it (the rest is round-off), but its fitted part is a 1e-7 of the noise
    model's std, below NEGLIGIBLE_EFFECT: not a term to name; at 1e-9 m it is named."""
    nominal = NOMINALS[("pus", 60)]
    rng = np.random.default_rng(61)
    c = reflectors(nominal, 3, rng)
    exact = measure(perturbed(nominal, 4), c, tracker_at(False), 60, rng)
    noise = PointNoise(10e-6, 0.0, 1e-6)
    named = {}
    for size in (1e-12, 1e-9):
        m = _with_reading_error(exact, "thermal", size)
        campaign = ChainPointCampaign(nominal.design, c, m, 60, noise, "drift", "base")
        result = identify_chain_points(
            nominal.design, c, m, 60, "gls", NoiseChoice(noise, "given"), "drift", "base"
        )
        tests = term_tests(
            campaign.observations(noise), campaign.estimate_of(result), m.encoders,
            TermSettings(),
        )  # fmt: skip
        thermal = next(t for t in tests if t.term == "thermal")
        assert thermal.p_value < 1e-10, thermal
        named[size] = [t.term for t in missing_terms(tests)]
        assert (thermal.effect < NEGLIGIBLE_EFFECT) == (size == 1e-12), thermal
    assert named == {1e-12: [], 1e-9: ["thermal"]}, named
