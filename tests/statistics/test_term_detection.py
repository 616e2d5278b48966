"""Detection of unmodelled terms: a likelihood-ratio (F) test per candidate term."""

from __future__ import annotations

import numpy as np
import pytest

from calib.estimation.gls import identify_gls
from calib.estimation.problem import Estimate
from calib.estimation.result import IdentificationResult
from calib.estimation.terms_gls import PoseLegLengths
from calib.mechanism.design import Design, default_design
from calib.mechanism.terms import Covariates
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.term_tests import FALSE_ALARM, TermTest, missing_terms, term_tests
from tests.terms_data import SETTINGS, covariates, noisy, planted, term_campaign
from tests.tracker_data import perturbed, poses

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def _at(
    design: Design, m: Measurements, model: int, result: IdentificationResult
) -> list[TermTest]:
    """The term tests of a fit without terms, at its estimate."""
    obs = PoseLegLengths(design, m, model, NOISE, tracker=result.frames is not None)  # type: ignore[arg-type]
    return term_tests(obs, Estimate(result.design, result.frames), m.encoders, SETTINGS)


def _tests(m: Measurements) -> list[TermTest]:
    design = default_design()
    return _at(design, m, 48, identify_gls(design, m, 48, NOISE))


def _campaign(seed: int, terms: dict[str, np.ndarray], recorded: bool = True) -> Measurements:
    rng = np.random.default_rng(seed)
    design = default_design()
    truth = perturbed(design, 48, rng)
    n = 60
    p, R = poses(design, n, rng)
    cov = covariates(n, rng)
    m = noisy(term_campaign(truth, terms, p, R, cov), NOISE, rng)
    if recorded:
        return m
    return Measurements(m.positions, m.quaternions, m.encoders, m.metadata, Covariates())


@pytest.mark.parametrize("term", ["thermal", "backlash", "compliance"])
def test_a_planted_term_is_named(term: str) -> None:
    coeffs = planted(default_design(), np.random.default_rng(30))
    # 200 kg deflect the legs by ~1 um, far below the 10 um tracker: ten times the
    # compliance (a 2 t payload's deflection) is what the test must see.
    size = 10.0 if term == "compliance" else 1.0
    found = missing_terms(_tests(_campaign(31, {term: size * coeffs[term]})))
    assert [t.term for t in found][:1] == [term]


def test_a_drift_along_the_rows_is_named_thermal_without_a_temperature_column() -> None:
    coeffs = planted(default_design(), np.random.default_rng(32))
    found = missing_terms(_tests(_campaign(33, {"thermal": coeffs["thermal"]}, False)))
    assert [t.term for t in found][:1] == ["thermal"]
    assert "row order" in found[0].describe()


@pytest.mark.parametrize("recorded", [True, False])
def test_clean_data_name_no_term(recorded: bool) -> None:
    for seed in range(40, 50):
        assert missing_terms(_tests(_campaign(seed, {}, recorded))) == [], seed


@pytest.mark.slow
def test_the_p_values_on_clean_data_are_uniform() -> None:
    """The stated false-alarm rate holds: on clean data each candidate's p-value is
    uniform, so P(p < 0.1) = 0.1 (200 campaigns x 3 candidates: 0.1 +- 0.012, band 4
    sigma) and the family-wise rate at FALSE_ALARM is far below one campaign in 200."""
    p = np.array([t.p_value for seed in range(200) for t in _tests(_campaign(1000 + seed, {}))])
    assert p.size == 600
    assert 0.05 <= np.mean(p < 0.1) <= 0.15, np.mean(p < 0.1)
    assert np.sum(p < FALSE_ALARM / 3) <= 2


def test_tracker_frame_detection_names_the_term_and_nothing_on_clean_data() -> None:
    from calib.mechanism.frames import platform_in_tracker
    from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
    from tests.tracker_data import random_frames

    design = default_design()
    coeffs = planted(design, np.random.default_rng(34))
    named = []
    for seed, terms in ((35, {}), (36, {}), (37, {"backlash": coeffs["backlash"]})):
        m = _campaign(seed, terms)
        frames = random_frames(design, np.random.default_rng(seed))
        p, R = platform_in_tracker(frames, m.positions, quat_to_matrix(m.quaternions))
        m = Measurements(p, matrix_to_quat(R), m.encoders, m.metadata, m.covariates)
        result = identify_gls(design, m, 48, NOISE, frame="tracker")
        tests = _at(design, m, 48, result)
        named.append([t.term for t in missing_terms(tests)])
    assert named == [[], [], ["backlash"]]


def test_a_missing_leg_scale_is_not_named_a_term() -> None:
    """Model 42 on data with leg-scale errors: the residuals follow each leg's
    displacement (the per-leg trend test's finding), which the row-order motion
    direction correlates with; the term tests hold the missing scales as nuisance."""
    design = default_design()
    for seed in (60, 61, 62):
        rng = np.random.default_rng(seed)
        truth = perturbed(design, 48, rng)
        truth = truth.with_theta(
            np.concatenate([truth.to_theta(42), 1 + 3 * (truth.leg_scales - 1)])
        )
        p, R = poses(design, 80, rng)
        clean = term_campaign(truth, {}, p, R, Covariates())
        m = noisy(clean, NOISE, rng)
        result = identify_gls(design, m, 42, NOISE)
        tests = _at(design, m, 42, result)
        assert missing_terms(tests) == [], seed
