"""Point data with the non-geometric terms (calib.estimation.terms_points): the extended
Jacobian, noise-free recovery of hidden terms, the bound in Monte Carlo, refusals."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.core import identify
from calib.estimation.gauge import design_in_gauge, gauge_transforms
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.paper import SolverOptions
from calib.estimation.point_problem import PointEstimate
from calib.estimation.point_procedure import identify_point_measurements, point_observations
from calib.estimation.terms_model import TermEstimate, TermModel, TermObservations
from calib.estimation.terms_points import PointLegLengths, point_leg_lengths
from calib.files.design_json import design_to_dict
from calib.mechanism.design import Design, default_design
from calib.mechanism.frames import Transform
from calib.mechanism.ik import leg_lengths
from calib.mechanism.terms import Covariates, leg_forces
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from calib.statistics.term_tests import FALSE_ALARM, term_tests
from calib.warning_records import WarningCode
from tests.cli_driver import run
from tests.point_data import targets_for
from tests.terms_data import SETTINGS, covariates, planted
from tests.tracker_data import perturbed, poses, random_frames

Array = NDArray[np.float64]
NOISE = PointNoise(10e-6, 0.0, 1e-6)
TERMS = ("thermal", "backlash", "compliance")


@dataclass(frozen=True, eq=False)
class Scene:
    """A point campaign's truth (scene()), measured noise-free or with noise."""

    nominal: Design
    truth: Design
    coefficients: dict[str, Array]
    targets: Array
    tb: Transform
    p: Array
    R: Array
    cov: Covariates

    def measure(
        self, noise: PointNoise | None = None, rng: np.random.Generator | None = None
    ) -> PointMeasurements:
        return point_campaign(
            self.truth, self.coefficients, self.targets, self.tb, self.p, self.R, self.cov,
            noise, rng,
        )  # fmt: skip


def point_campaign(
    truth: Design,
    coefficients: dict[str, Array],
    c: Array,
    tb: Transform,
    p: Array,
    R: Array,
    cov: Covariates,
    noise: PointNoise | None = None,
    rng: np.random.Generator | None = None,
) -> PointMeasurements:
    """Reflectors at the true poses; encoders with L0 + s q + terms = |l| there."""
    length = leg_lengths(truth, p, R)
    assert cov.temperature is not None and cov.direction is not None and SETTINGS.load
    mass = cov.mass if cov.mass is not None else np.full(len(p), SETTINGS.load.mass)
    extra = coefficients["thermal"] * (cov.temperature - SETTINGS.temperature_ref)
    extra = extra + coefficients["backlash"] * cov.direction
    extra = extra + coefficients["compliance"] * leg_forces(truth, p, R, mass, SETTINGS.load)
    q = (length - truth.leg_offsets - extra) / truth.leg_scales
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    if noise is not None and rng is not None:
        y = y + rng.normal(0.0, noise.sigma_point, y.shape)
        q = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return PointMeasurements(y, q, {}, cov)


def scene(seed: int, n: int, k: int, frame: str = "tracker") -> Scene:
    """A perturbed truth already in the nominal's gauge (the load's centre and gravity
    are referred to the nominal's frames, so the gauge is fixed by them: the estimate is
    reported there), hidden terms, targets, a tracker frame (identity in the base frame),
    poses and covariates."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    G, H = gauge_transforms(truth, nominal)
    G = G if frame == "tracker" else Transform.identity()
    truth = design_in_gauge(truth, G, H)
    coefficients = planted(nominal, rng)
    c = targets_for(nominal, k, rng)
    tb = random_frames(nominal, rng).base_in_tracker if frame == "tracker" else None
    p, R = poses(nominal, n, rng)
    return Scene(
        nominal, truth, coefficients, c, tb or Transform.identity(), p, R, covariates(n, rng)
    )


def given(noise: PointNoise) -> NoiseChoice[PointNoise]:
    return NoiseChoice(noise, "noise given", kind="given")


def test_term_columns_match_central_differences() -> None:
    s = scene(11, 8, 3)
    m = s.measure()
    tm = TermModel(TERMS, SETTINGS)
    obs = TermObservations(PointLegLengths(s.nominal, m, 48, NOISE, s.targets), tm)
    x = np.concatenate([s.coefficients[t] for t in TERMS]) * 0.5
    est = TermEstimate(PointEstimate(s.truth, s.tb, s.targets), x)
    lin = obs.linearise(est)
    h = 1e-3  # the residuals are linear in the coefficients but for the forces' poses
    for col in range(48, 48 + 18):
        scale = 1e-6 if col < 60 else 1e-9
        e = np.zeros(len(obs.names))
        e[col] = h * scale
        up, down = (obs.linearise(obs.update(est, s * e)).residuals for s in (1.0, -1.0))
        fd = (up - down) / (2 * h * scale)
        # The FK tolerance (1e-13 m) over the step (1e-9 m for the thermal column's
        # 1e-6 m/K x 1 K) bounds the difference's error: 1e-4 relative at worst.
        np.testing.assert_allclose(lin.jacobian[..., col], fd, rtol=0, atol=2e-4 * np.abs(fd).max())


@pytest.mark.parametrize("method", ["gls", "gls-robust"])
@pytest.mark.parametrize("frame", ["tracker", "base"])
def test_noise_free_points_give_back_hidden_terms(frame: str, method: str) -> None:
    s = scene(21, 80, 3, frame)
    tm = TermModel(TERMS, SETTINGS)
    result = identify_point_measurements(
        s.nominal, s.targets + 1e-3, s.measure(), 48, method, given(NOISE), "p.csv", frame, tm
    )
    assert result.terms is not None and result.targets is not None
    # Round-off of the points (1e-16 relative) through the forward kinematics: measured
    # 6e-14 m (theta) and 2e-15 m (targets).
    assert np.abs(result.theta - s.truth.to_theta(48)).max() <= 1e-11
    assert np.abs(result.targets - s.targets).max() <= 1e-11
    for t in TERMS:
        err = np.abs(result.terms.values[t] - s.coefficients[t]).max()
        # As for pose data: measured 7e-12 (thermal, backlash) to 2e-9 (compliance, whose
        # forces change less from pose to pose) of the coefficients.
        assert err <= 1e-8 * np.abs(s.coefficients[t]).max(), (t, err)
    assert result.parameter_std.shape == (48 + 18,)
    assert "terms modelled: thermal, backlash, compliance" in result.notes[1]


@pytest.mark.slow
def test_noisy_point_estimates_of_the_terms_match_their_reported_std() -> None:
    """Monte Carlo: the errors of theta and the 18 coefficients over their parameter_std
    (the extended model's inverse Fisher information) have mean square 1."""
    s = scene(31, 50, 3)
    rng = np.random.default_rng(32)
    tm = TermModel(TERMS, SETTINGS)
    want = np.concatenate([s.truth.to_theta(48), *(s.coefficients[t] for t in TERMS)])
    z2 = []
    for _ in range(30):
        m = s.measure(NOISE, rng)
        result = identify_point_measurements(
            s.nominal, s.targets, m, 48, "gls", given(NOISE), "p.csv", "tracker", tm
        )
        assert result.terms is not None
        got = np.concatenate([result.theta, result.terms.vector()])
        z2.append(((got - want) / result.parameter_std) ** 2)
    z = np.array(z2)
    print(z[:, 48:].mean(), z[:, :48].mean())
    # 30 trials x 18 coefficients: the mean of z^2 is 1 +- ~0.08 (chi-square, correlated
    # coefficients widen it); 0.7..1.35 is a 4-sigma band.
    assert 0.7 <= z[:, 48:].mean() <= 1.35, z[:, 48:].mean()
    assert 0.7 <= z[:, :48].mean() <= 1.35, z[:, :48].mean()


def test_point_terms_refuse_a_missing_column_naming_it() -> None:
    s = scene(41, 30, 3)
    m = s.measure()
    tm = TermModel(TERMS, SETTINGS)
    no_temp = PointMeasurements(m.points, m.encoders, {}, Covariates(None, s.cov.direction))
    with pytest.raises(CalibError, match=r"p\.csv: --terms thermal needs a column temp"):
        identify_point_measurements(
            s.nominal, s.targets, no_temp, 48, "gls", given(NOISE), "p.csv", "tracker", tm
        )
    assert s.cov.direction is not None
    one_side = np.abs(s.cov.direction)
    flat = PointMeasurements(m.points, m.encoders, {}, Covariates(s.cov.temperature, one_side))
    with pytest.raises(CalibError, match="column dir1 has one direction"):
        identify_point_measurements(
            s.nominal, s.targets, flat, 48, "gls", given(NOISE), "p.csv", "base", tm
        )


def test_cli_point_data_with_terms_identify_validate_register(tmp_path: Path) -> None:
    """A point CSV with temp, dir1..dir6 and mass columns: identify gives the terms back,
    validate and register apply them to a held-out campaign of the same machine."""
    s = scene(51, 60, 3)
    held = scene(51, 30, 3)  # the same machine, other poses
    held = Scene(s.nominal, s.truth, s.coefficients, s.targets, s.tb, held.p, held.R, held.cov)
    write_point_csv(s.measure(), tmp_path / "m.csv")
    write_point_csv(held.measure(), tmp_path / "h.csv")
    noise = {"point_noise": {"sigma_point": 1e-5, "distance_coefficient": 0.0,
                             "sigma_encoder": 1e-6}}  # fmt: skip
    for name in ("m", "h"):
        (tmp_path / f"{name}.meta.json").write_text(json.dumps(noise))
    doc = {**design_to_dict(s.nominal), **SETTINGS.to_dict(), "targets": s.targets.tolist()}
    (tmp_path / "n.json").write_text(json.dumps(doc))
    code, _, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--model", "48",
         "--frame", "tracker", "--terms", "thermal,backlash,compliance"]
    )  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["terms"] == list(TERMS) and len(result["parameter_std"]) == 48 + 18
    np.testing.assert_allclose(result["leg_backlash"], s.coefficients["backlash"], rtol=1e-8)
    code, _, err = run(
        ["calib", "validate", "--geometry", str(tmp_path / "r.json"), "--measurements",
         str(tmp_path / "h.csv"), "--frame", "tracker", "--out", str(tmp_path / "v.json")]
    )  # fmt: skip
    assert code == 0, err
    # Noise-free: the held-out points fit to round-off (measured 5e-15 m).
    assert json.loads((tmp_path / "v.json").read_text())["after"]["point_rms_m"] <= 1e-12
    # The same geometry without its terms leaves their micrometres in the points.
    plain = {k: v for k, v in result.items() if k not in ("terms", "leg_thermal",
             "leg_backlash", "leg_compliance")}  # fmt: skip
    plain["parameter_std"] = result["parameter_std"][:48]
    (tmp_path / "p.json").write_text(json.dumps(plain))
    code, _, err = run(
        ["calib", "validate", "--geometry", str(tmp_path / "p.json"), "--measurements",
         str(tmp_path / "h.csv"), "--frame", "tracker", "--out", str(tmp_path / "w.json")]
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((tmp_path / "w.json").read_text())["after"]["point_rms_m"] > 1e-6
    code, _, err = run(
        ["calib", "register", "--geometry", str(tmp_path / "r.json"), "--measurements",
         str(tmp_path / "h.csv"), "--out", str(tmp_path / "g.json")]
    )  # fmt: skip
    assert code == 0, err
    again = json.loads((tmp_path / "g.json").read_text())
    assert again["registration"]["point_rms_m"] <= 1e-12  # measured 5e-15 m
    np.testing.assert_allclose(again["base_in_tracker"]["position"], s.tb.position, atol=1e-12)


def test_point_terms_take_noise_estimate_and_gls_robust_rejects_a_blunder() -> None:
    s = scene(61, 80, 3)
    m = s.measure(NOISE, np.random.default_rng(62))
    tm = TermModel(TERMS, SETTINGS)
    estimate = NoiseChoice(NOISE, "estimated", estimate=True, kind="estimated")
    found = identify_point_measurements(
        s.nominal, s.targets, m, 48, "gls", estimate, "p.csv", "tracker", tm
    )
    assert found.point_noise is not None and found.terms is not None
    # REML of the extended model: 80 x 9 residuals less 81 unknowns, so the point sigma's
    # std is about 10 um / sqrt(2 x 650) = 0.28 um; 4 of them around the truth.
    assert abs(found.point_noise.sigma_point - NOISE.sigma_point) <= 1.1e-6
    points = m.points.copy()
    points[13, 1, 0] += 1e-3  # a 1 mm blunder on one reflector
    bad = PointMeasurements(points, m.encoders, {}, m.covariates)
    robust = identify_point_measurements(
        s.nominal, s.targets, bad, 48, "gls-robust", given(NOISE), "p.csv", "tracker", tm
    )
    assert robust.outliers == (13,) and robust.terms is not None
    kept = m.subset(np.setdiff1d(np.arange(80), [13]))
    clean = identify_point_measurements(
        s.nominal, s.targets, kept, 48, "gls", given(NOISE), "p.csv", "tracker", tm
    )
    assert clean.terms is not None
    # The refit on the kept rows is plain GLS on them: the same solution (measured 7e-12).
    np.testing.assert_allclose(robust.terms.vector(), clean.terms.vector(), rtol=1e-9, atol=0)


def hiding(s: Scene, sizes: dict[str, float]) -> Scene:
    """`s` with only the terms of `sizes` hidden, their coefficients times the size."""
    c = {t: sizes.get(t, 0.0) * s.coefficients[t] for t in TERMS}
    return Scene(s.nominal, s.truth, c, s.targets, s.tb, s.p, s.R, s.cov)


def named_terms(
    s: Scene, seed: int, frame: str = "tracker", tm: TermModel | None = None
) -> list[str]:
    """The missing terms a GLS identification of `s` (noisy, without terms or with `tm`)
    names, most significant first, and nothing else."""
    m = s.measure(NOISE, np.random.default_rng(seed))
    result = identify_point_measurements(
        s.nominal, s.targets, m, 48, "gls", given(NOISE), "p.csv", frame, tm, SETTINGS
    )
    found = [w.message for w in result.warnings if w.code is WarningCode.MISSING_TERM]
    named = [t for text in found for t in TERMS if text.endswith(f"try --terms {t}")]
    assert len(named) == len(found), found
    return named


@pytest.mark.parametrize("term", TERMS)
def test_a_hidden_term_is_named_on_point_data(term: str) -> None:
    # As for pose data: ten times the compliance (a 2 t payload) is what must be seen.
    s = hiding(scene(71, 60, 3), {term: 10.0 if term == "compliance" else 1.0})
    assert named_terms(s, 72)[:1] == [term]


def test_point_data_drift_along_the_rows_is_named_thermal_without_a_temp_column() -> None:
    s = hiding(scene(73, 60, 3), {"thermal": 1.0})
    m = s.measure(NOISE, np.random.default_rng(74))
    bare = PointMeasurements(m.points, m.encoders, {}, Covariates())
    result = identify_point_measurements(
        s.nominal, s.targets, bare, 48, "gls", given(NOISE), "p.csv", "tracker", None, SETTINGS
    )
    found = [w.message for w in result.warnings if w.code is WarningCode.MISSING_TERM]
    assert len(found) == 1 and "row order" in found[0] and found[0].endswith("--terms thermal")
    advice = next(w.message for w in result.warnings if w.code is WarningCode.INADEQUATE)
    assert "try --terms thermal" in advice


def test_point_data_with_terms_modelled_name_the_one_still_hidden() -> None:
    s = hiding(scene(75, 60, 3), {"backlash": 1.0, "thermal": 1.0})
    assert named_terms(s, 76, tm=TermModel(("backlash",), SETTINGS)) == ["thermal"]
    assert named_terms(s, 76, tm=TermModel(("backlash", "thermal"), SETTINGS)) == []


@pytest.mark.parametrize("frame", ["tracker", "base"])
def test_clean_point_data_name_no_term(frame: str) -> None:
    for seed in range(80, 90):
        assert named_terms(hiding(scene(seed, 40, 3, frame), {}), seed + 100, frame) == [], seed


@pytest.mark.slow
def test_point_term_p_values_on_clean_data_are_uniform() -> None:
    """The stated false-alarm rate holds on point data: each candidate's p-value is
    uniform, P(p < 0.1) = 0.1 (150 campaigns x 3 candidates: 0.1 +- 0.014 were they
    independent, more as a campaign's candidates share its residuals; band 4 sigma;
    measured 0.144 here, 0.07..0.12 per candidate over 300 other campaigns of 30 and
    80 poses), and at FALSE_ALARM / 3 at most two in 450 (expected 0.15, measured 0)."""
    p = []
    for seed in range(150):
        s = hiding(scene(2000 + seed, 30, 3), {})
        m = s.measure(NOISE, np.random.default_rng(3000 + seed))
        obs = point_leg_lengths(point_observations(s.nominal, s.targets, m, 48, NOISE, "tracker"))
        r = identify(obs, SolverOptions())
        assert r.frames is not None and r.targets is not None
        at = PointEstimate(r.design, r.frames.base_in_tracker, r.targets)
        p += [t.p_value for t in term_tests(obs, at, m.encoders, SETTINGS)]
    assert len(p) == 450
    assert 0.1 - 0.056 <= np.mean(np.array(p) < 0.1) <= 0.1 + 0.056, np.mean(np.array(p) < 0.1)
    assert np.sum(np.array(p) < FALSE_ALARM / 3) <= 2


def test_point_noise_estimate_is_taken_again_on_the_poses_gls_robust_keeps() -> None:
    """As for pose data: a 1 mm blunder inflates the noise estimated on every pose (to
    ~39 um here), so once gls-robust rejects it the noise is estimated again on the
    poses kept and the result weighted by that."""
    s = hiding(scene(61, 80, 3), {})
    m = s.measure(NOISE, np.random.default_rng(62))
    points = m.points.copy()
    points[13, 1, 0] += 1e-3
    bad = PointMeasurements(points, m.encoders, {}, m.covariates)
    choice = NoiseChoice(NOISE, "estimated", estimate=True, kind="estimated")
    robust = identify_point_measurements(
        s.nominal, s.targets, bad, 48, "gls-robust", choice, "p.csv", "tracker"
    )
    assert robust.outliers == (13,) and robust.point_noise is not None
    assert robust.notes[0].endswith("(on the poses kept)")
    kept = m.subset(np.setdiff1d(np.arange(80), [13]))
    clean = identify_point_measurements(
        s.nominal, s.targets, kept, 48, "gls", choice, "p.csv", "tracker"
    )
    # The same rows, the same REML: the same noise and solution (to the iterations' 1e-9).
    assert clean.point_noise is not None
    assert robust.point_noise.sigma_point == pytest.approx(clean.point_noise.sigma_point, rel=1e-9)
    np.testing.assert_allclose(robust.theta, clean.theta, rtol=0, atol=1e-12)
    # 720 residuals: the sigma's REML std is ~0.3 um; 4 of them around the truth.
    assert abs(robust.point_noise.sigma_point - NOISE.sigma_point) <= 1.3e-6


def test_a_missing_leg_scale_on_point_data_is_not_named_a_term() -> None:
    """Model 42 on point data with leg-scale errors: the missing scales join the tests as
    nuisance columns through dr/dL (the per-leg trend test names them), so the motion
    direction along the rows, which correlates with the displacement, names no term."""
    for seed in (95, 96, 97):
        s = hiding(scene(seed, 60, 3), {})
        scales = np.concatenate([s.truth.to_theta(42), 1 + 3 * (s.truth.leg_scales - 1)])
        s = dataclasses.replace(s, truth=s.truth.with_theta(scales))
        m = s.measure(NOISE, np.random.default_rng(seed + 10))
        bare = PointMeasurements(m.points, m.encoders, {}, Covariates())
        result = identify_point_measurements(
            s.nominal, s.targets, bare, 42, "gls", given(NOISE), "p.csv", "tracker"
        )
        assert not [w for w in result.warnings if w.code is WarningCode.MISSING_TERM], seed
        assert any(w.code is WarningCode.MODEL_ERROR for w in result.warnings), seed
