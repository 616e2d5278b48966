"""The non-geometric terms: covariates, leg forces, Jacobian columns, identification."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import CalibError
from calib.estimation.gauge import design_in_gauge, frames_in_gauge, gauge_transforms
from calib.estimation.terms_gls import (
    TermModel,
    identify_gls_terms,
    identify_robust_terms,
    linearise_terms,
)
from calib.mechanism.design import N_LEGS, default_design
from calib.mechanism.ik import inverse_jacobian
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
from calib.mechanism.terms import (
    Covariates,
    TermSettings,
    check_covariates,
    leg_forces,
    parse_terms,
)
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from tests.designs import DESIGNS
from tests.terms_data import SETTINGS, covariates, noisy, planted, term_campaign
from tests.tracker_data import perturbed, poses, random_frames

NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def test_leg_forces_balance_the_load_by_an_independent_computation() -> None:
    """Sum of the leg forces on the platform and their moments about the centre of mass
    (not the platform origin the solver uses) cancel the weight."""
    design = default_design()
    rng = np.random.default_rng(11)
    p, R = poses(design, 5, rng)
    load = SETTINGS.load
    assert load is not None
    mass = rng.uniform(10.0, 300.0, 5)
    f = leg_forces(design, p, R, mass, load)
    g = np.asarray(load.gravity)
    for j in range(5):
        a = p[j] + design.platform_joints @ R[j].T  # joints in the base frame
        legs = a - design.base_joints
        u = legs / np.linalg.norm(legs, axis=1)[:, None]
        on_platform = -f[j][:, None] * u
        com = p[j] + R[j] @ np.asarray(load.com)
        force = on_platform.sum(0) + mass[j] * g
        moment = np.cross(a - com, on_platform).sum(0)
        scale = mass[j] * 9.81
        assert np.abs(force).max() <= 1e-12 * scale
        assert np.abs(moment).max() <= 1e-12 * scale
    # A payload under gravity compresses the legs of an upright hexapod: f < 0.
    assert np.all(f < 0)
    assert inverse_jacobian(design, p, R).shape == (5, 6, 6)


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_term_jacobian_columns_match_finite_differences(frame: str) -> None:
    design = default_design()
    rng = np.random.default_rng(12)
    truth = perturbed(design, 48, rng)
    p, R = poses(design, 9, rng)
    cov = covariates(9, rng)
    coeffs = planted(design, rng)
    frames = random_frames(design, rng) if frame == "tracker" else None
    m = term_campaign(truth, coeffs, p, R, cov, frames)
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    c0 = np.concatenate([coeffs[t] for t in tm.terms]) * 0.5
    lin = linearise_terms(design, c0, m, 48, NOISE, frames, tm)
    W = lin.whitened_jacobian
    for col in range(48, 48 + tm.size):
        h = 1e-6 if col < 60 else 1e-12  # m/K and m, then m/N
        up, down = c0.copy(), c0.copy()
        up[col - 48] += h
        down[col - 48] -= h
        wu = linearise_terms(design, up, m, 48, NOISE, frames, tm).whitened
        wd = linearise_terms(design, down, m, 48, NOISE, frames, tm).whitened
        # The residual is linear in the coefficients: central differences are exact to
        # round-off of the whitened residuals (~1e-16 x their size / h).
        fd = (wu - wd) / (2 * h)
        scale = np.abs(W[..., col]).max()
        assert np.abs(fd - W[..., col]).max() <= 1e-6 * scale


@pytest.mark.parametrize("name", sorted(DESIGNS))
@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_noise_free_planted_terms_come_back(name: str, frame: str) -> None:
    design = DESIGNS[name]
    rng = np.random.default_rng(13)
    truth = perturbed(design, 48, rng)
    n = 80
    p, R = poses(design, n, rng)
    cov = covariates(n, rng)
    coeffs = planted(design, rng)
    frames = random_frames(design, rng) if frame == "tracker" else None
    if frames is not None:
        # The truth in the nominal's gauge: the estimate is reported there.
        G, H = gauge_transforms(truth, design)
        truth, frames = design_in_gauge(truth, G, H), frames_in_gauge(frames, G, H)
    m = term_campaign(truth, coeffs, p, R, cov, frames)
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    start = None
    if frames is not None:
        from calib.estimation.pose_model import register_frames

        start = register_frames(design, m, NOISE).frames
    result = identify_gls_terms(design, m, 48, NOISE, tm, start)
    size = float(np.linalg.norm(design.platform_joints, axis=1).mean())
    assert np.abs(result.theta - truth.to_theta(48))[:42].max() <= 1e-9 * size
    assert result.terms is not None
    for t in tm.terms:
        err = np.abs(result.terms.values[t] - coeffs[t]).max()
        # Round-off of the leg lengths (1e-16 relative) against term effects of ~1e-5 of
        # a leg, times the condition: measured 1e-12 (thermal, backlash) to 1e-10
        # (compliance, whose forces change less from pose to pose) of the coefficients.
        assert err <= 1e-8 * np.abs(coeffs[t]).max(), (t, err)
    assert result.parameter_std.shape == (48 + 18,)


def test_parse_terms_is_canonical_and_names_unknown() -> None:
    assert parse_terms("compliance,thermal") == ("thermal", "compliance")
    with pytest.raises(CalibError, match=r"unknown term.*heat"):
        parse_terms("heat")


def test_missing_or_constant_covariates_are_refused_naming_the_column() -> None:
    n = 10
    T = np.full((n, N_LEGS), 21.0)
    with pytest.raises(CalibError, match="column temp does not vary"):
        check_covariates(("thermal",), Covariates(T), SETTINGS, "m.csv")
    with pytest.raises(CalibError, match="needs a column temp"):
        check_covariates(("thermal",), None, SETTINGS, "m.csv")
    d = np.where(np.arange(n)[:, None] % 2 == 0, 1.0, -1.0) * np.ones((n, N_LEGS))
    d[:, 3] = 1.0
    with pytest.raises(CalibError, match="column dir4 has one direction"):
        check_covariates(("backlash",), Covariates(None, d), SETTINGS, "m.csv")
    with pytest.raises(CalibError, match=r"needs columns dir1\.\.dir6"):
        check_covariates(("backlash",), Covariates(T), SETTINGS, "m.csv")
    with pytest.raises(CalibError, match="needs the load"):
        check_covariates(("compliance",), None, TermSettings(), "m.csv")
    forces = np.ones((n, N_LEGS))
    with pytest.raises(CalibError, match="force of leg 1 does not vary"):
        check_covariates(("compliance",), None, SETTINGS, "m.csv", forces)
    _ = Measurements(np.zeros((n, 3)), matrix_to_quat(np.repeat(np.eye(3)[None], n, 0)), d)


@pytest.mark.slow
def test_noisy_estimates_of_the_terms_match_their_reported_std() -> None:
    """Monte Carlo: the errors of theta and the 18 coefficients over their parameter_std
    (the inverse Fisher information) have mean square 1 (the bound is attained)."""
    design = default_design()
    rng = np.random.default_rng(15)
    truth = perturbed(design, 48, rng)
    n, trials = 60, 60
    p, R = poses(design, n, rng)
    cov = covariates(n, rng)
    coeffs = planted(design, rng)
    clean = term_campaign(truth, coeffs, p, R, cov)
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    want = np.concatenate([truth.to_theta(48), *(coeffs[t] for t in tm.terms)])
    z2 = []
    for _ in range(trials):
        result = identify_gls_terms(design, noisy(clean, NOISE, rng), 48, NOISE, tm)
        assert result.terms is not None
        got = np.concatenate([result.theta, result.terms.vector()])
        z2.append(((got - want) / result.parameter_std) ** 2)
    z = np.array(z2)
    # 60 trials x 18 coefficients: the mean of z^2 is 1 +- ~0.05 (chi-square, correlated
    # coefficients widen it); 0.8..1.25 is a 4-sigma band.
    assert 0.8 <= z[:, 48:].mean() <= 1.25, z[:, 48:].mean()
    assert 0.8 <= z[:, :48].mean() <= 1.25, z[:, :48].mean()


def test_gls_robust_with_terms_rejects_a_blunder_and_keeps_the_terms() -> None:
    design = default_design()
    rng = np.random.default_rng(16)
    truth = perturbed(design, 48, rng)
    n = 80
    p, R = poses(design, n, rng)
    cov = covariates(n, rng)
    coeffs = planted(design, rng)
    m = noisy(term_campaign(truth, coeffs, p, R, cov), NOISE, rng)
    q = m.encoders.copy()
    q[17, 2] += 2e-3  # a 2 mm blunder on one reading
    bad = Measurements(m.positions, m.quaternions, q, m.metadata, m.covariates)
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    result = identify_robust_terms(design, bad, 48, NOISE, tm)
    assert result.outliers == (17,)
    clean = identify_gls_terms(design, m.subset(np.setdiff1d(np.arange(n), [17])), 48, NOISE, tm)
    assert result.terms is not None and clean.terms is not None
    np.testing.assert_allclose(result.terms.vector(), clean.terms.vector(), rtol=1e-9, atol=0)


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_chunked_normal_equations_give_the_dense_estimate(frame: str) -> None:
    from calib.estimation.pose_model import register_frames
    from calib.estimation.terms_large import identify_gls_terms_large

    design = default_design()
    rng = np.random.default_rng(17)
    truth = perturbed(design, 48, rng)
    n = 300
    p, R = poses(design, n, rng)
    frames = random_frames(design, rng) if frame == "tracker" else None
    clean = term_campaign(truth, planted(design, rng), p, R, covariates(n, rng))
    m = noisy(clean, NOISE, rng)
    if frames is not None:
        from calib.mechanism.frames import platform_in_tracker

        p_t, R_t = platform_in_tracker(frames, p, quat_to_matrix(m.quaternions))
        m = Measurements(p_t, matrix_to_quat(R_t), m.encoders, m.metadata, m.covariates)
    start = None if frames is None else register_frames(design, m, NOISE).frames
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    dense = identify_gls_terms(design, m, 48, NOISE, tm, start)
    large = identify_gls_terms_large(design, m, 48, NOISE, tm, start, chunk=64)
    assert dense.terms is not None and large.terms is not None
    # The same fixed point: the difference is round-off against the estimates' std.
    diff = np.concatenate([large.theta - dense.theta, large.terms.vector() - dense.terms.vector()])
    assert np.max(np.abs(diff) / dense.parameter_std) <= 1e-6
    np.testing.assert_allclose(large.parameter_std, dense.parameter_std, rtol=1e-6)


def test_noise_estimate_with_terms_finds_the_tracker_sigma() -> None:
    from calib.estimation.terms_gls import estimate_noise_terms

    design = default_design()
    rng = np.random.default_rng(18)
    truth = perturbed(design, 48, rng)
    n = 300
    p, R = poses(design, n, rng)
    m = noisy(term_campaign(truth, planted(design, rng), p, R, covariates(n, rng)), NOISE, rng)
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    found = estimate_noise_terms(design, m, 48, None, tm)
    c = found.components
    # 1800 residuals: the position sigma is determined to a few percent (its REML std).
    assert abs(found.noise.sigma_position - 1e-5) <= 4 * c.std_error[0]
    assert abs(found.noise.sigma_rotation - 5e-5) <= 4 * c.std_error[1]


def test_identify_with_terms_takes_noise_estimate() -> None:
    from calib.estimation.noise_source import NoiseChoice
    from calib.estimation.terms_procedure import identify_with_terms

    design = default_design()
    rng = np.random.default_rng(19)
    truth = perturbed(design, 48, rng)
    n = 200
    p, R = poses(design, n, rng)
    m = noisy(term_campaign(truth, planted(design, rng), p, R, covariates(n, rng)), NOISE, rng)
    tm = TermModel(("thermal", "backlash"), SETTINGS)
    choice = NoiseChoice(NOISE, "estimated", estimate=True)
    result = identify_with_terms(design, m, 48, "gls", choice, tm)
    assert result.notes[0].startswith("noise estimated from the residuals")
    assert any("no test here" in note for note in result.notes)


def test_the_papers_method_with_terms_gives_them_back_noise_free() -> None:
    from calib.estimation.terms_paper import identify_paper_terms

    design = default_design()
    rng = np.random.default_rng(20)
    truth = perturbed(design, 48, rng)
    n = 80
    p, R = poses(design, n, rng)
    coeffs = planted(design, rng)
    m = term_campaign(truth, coeffs, p, R, covariates(n, rng))
    tm = TermModel(("thermal", "backlash", "compliance"), SETTINGS)
    result = identify_paper_terms(design, m, 48, tm)
    assert result.terms is not None
    assert np.abs(result.theta - truth.to_theta(48))[:42].max() <= 1e-9 * 0.3
    for t in tm.terms:
        err = np.abs(result.terms.values[t] - coeffs[t]).max()
        assert err <= 1e-8 * np.abs(coeffs[t]).max(), (t, err)
    assert result.parameter_std.shape == (66,)


def test_terms_noise_estimate_is_taken_again_on_the_poses_gls_robust_keeps() -> None:
    """A 1 mm blunder in one pose makes the noise estimated on every pose wrong (27.8 um,
    an orientation sigma of 0 and a 23 um encoder here): once gls-robust rejects it, the
    noise is estimated again on the poses kept, as without terms."""
    from calib.estimation.noise_source import NoiseChoice
    from calib.estimation.terms_procedure import identify_with_terms

    design = default_design()
    rng = np.random.default_rng(19)
    truth = perturbed(design, 48, rng)
    n = 200
    p, R = poses(design, n, rng)
    m = noisy(term_campaign(truth, planted(design, rng), p, R, covariates(n, rng)), NOISE, rng)
    positions = m.positions.copy()
    positions[17, 0] += 1e-3
    bad = Measurements(positions, m.quaternions, m.encoders, m.metadata, m.covariates)
    tm = TermModel(("thermal", "backlash"), SETTINGS)
    choice = NoiseChoice(NOISE, "estimated", estimate=True, kind="estimated")
    robust = identify_with_terms(design, bad, 48, "gls-robust", choice, tm)
    assert robust.outliers == (17,) and robust.notes[0].endswith("(on the poses kept)")
    kept = identify_with_terms(design, m.subset(np.setdiff1d(np.arange(n), [17])), 48, "gls",
                               choice, tm)  # fmt: skip
    # The same rows and the same REML: the same notes (noise figures) and solution.
    assert robust.notes[0] == kept.notes[0] + " (on the poses kept)"
    np.testing.assert_allclose(robust.theta, kept.theta, rtol=0, atol=1e-12)
