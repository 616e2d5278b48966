"""Point trackers on PUS and RSS machines: reflector campaigns made by the true chains'
inverse kinematics and reflectors placed here (not by the code under test's forward
kinematics), identified through `calib identify` (the one procedure) in both frames; the
point Jacobian against central differences; a Monte Carlo against the reported std;
validate and register; refusals by name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.stats import chi2

from calib.cli.main import main as calib_main
from calib.estimation.chain_gauge import chain_gauge_transforms, chains_in_gauge
from calib.estimation.chain_points import ChainPointEstimate, ChainPointObservations
from calib.estimation.core import identify
from calib.estimation.paper import SolverOptions
from calib.estimation.point_forward import chain_point_linearise, point_linearise
from calib.estimation.point_problem import PointObservations
from calib.files.chain_json import chain_design_to_dict, read_chain_design
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.frames import Transform, transform_from_dict
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from tests.chain_campaigns import run_main
from tests.chain_sets import chain_poses, perturbed, size

Array = NDArray[np.float64]
NOISE = PointNoise(10e-6, 0.0, 1e-6)
NOMINALS: dict[tuple[str, int], PusChains | RssChains] = {
    ("pus", 54): PusChains(default_pus_design(), 54),
    ("pus", 60): PusChains(default_pus_design(), 60),
    ("rss", 66): RssChains(rss_design()),
}


def reflectors(chains: ChainSet, k: int, rng: np.random.Generator) -> Array:
    """k reflectors (k, 3) [m] within the platform's size, up to half of it above."""
    c = rng.uniform(-0.8, 0.8, (k, 3)) * size(chains)
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    return c


def tracker_at(tracker: bool) -> Transform:
    """A tracker standing in the room (turned by about 2 rad), or the base frame itself."""
    if not tracker:
        return Transform.identity()
    return Transform(np.array([1.5, -0.4, 0.3]), rotvec_to_matrix(np.array([0.1, -0.2, 2.0])))


def measure(
    truth: ChainSet,
    c: Array,
    tb: Transform,
    n: int,
    rng: np.random.Generator,
    noise: PointNoise | None = None,
) -> PointMeasurements:
    """n poses in the stroke, their actuators by the true chains' IK, the reflectors c
    (k, 3) seen from tb; with `noise`, Gaussian point and actuator noise."""
    p, R = chain_poses(truth, n, rng)
    q = truth.inverse_kinematics(p, R)
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    if noise is not None:
        y = y + rng.normal(0.0, noise.sigma_point, y.shape)
        q = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return PointMeasurements(y, q)


def truth_in_gauge(truth: ChainSet, nominal: ChainSet, tracker: bool) -> tuple[ChainSet, Transform]:
    """The truth in the nominal's gauge, and its platform-frame change H (the targets')."""
    G, H = chain_gauge_transforms(truth, nominal)
    if not tracker:
        G = Transform.identity()
    return chains_in_gauge(truth, G, H), H


def write_campaign(tmp_path: Path, nominal: ChainSet, c0: Array, m: PointMeasurements) -> None:
    nom = chain_design_to_dict(nominal.design, scales=nominal.model == 60)
    nom["targets"] = c0.tolist()
    (tmp_path / "nominal.json").write_text(json.dumps(nom))
    write_point_csv(m, tmp_path / "cal.csv")


def identify_files(tmp_path: Path, model: int, frame: str, *extra: str) -> tuple[int, str, str]:
    return run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "nominal.json"),
        "--measurements", str(tmp_path / "cal.csv"), "--out", str(tmp_path / "result.json"),
        "--model", str(model), "--frame", frame, "--noise-pos", "1e-6", "--noise-enc", "0",
        *extra,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("kind", "model", "frame", "k"),
    [
        ("pus", 54, "base", 1),
        ("pus", 54, "tracker", 3),
        ("pus", 60, "base", 2),
        ("pus", 60, "tracker", 3),
        ("rss", 66, "base", 1),
        ("rss", 66, "tracker", 3),
    ],
)
def test_noise_free_points_give_back_every_parameter(
    kind: str, model: int, frame: str, k: int, tmp_path: Path
) -> None:
    """Through the command line, from the files: every chain parameter (in the gauge),
    target and the tracker frame back to the noise-free floor (round-off times the
    condition number, ~1e-12; 1e-10 m or rad leaves a margin), residuals ~1e-15 m."""
    rng = np.random.default_rng([11, model, k])
    nominal = NOMINALS[(kind, model)]
    truth = perturbed(nominal, 7)
    tracker = frame == "tracker"
    c, tb = reflectors(nominal, k, rng), tracker_at(tracker)
    write_campaign(
        tmp_path, nominal, c + rng.normal(0.0, 3e-3, c.shape), measure(truth, c, tb, 40, rng)
    )
    code, text, err = identify_files(tmp_path, model, frame)
    assert code == 0, err
    assert f"identified {model} parameters (gls)" in text
    content = json.loads((tmp_path / "result.json").read_text())
    assert content["architecture"] == kind.upper() and content["model"] == model
    found = chains_of(read_chain_design(tmp_path / "result.json"), model)
    assert isinstance(found, PusChains | RssChains)
    true_g, H = truth_in_gauge(truth, nominal, tracker)
    error = found.theta_in_chart(nominal) - true_g.theta_in_chart(nominal)  # type: ignore[arg-type,attr-defined]
    hidden = truth.theta_in_chart(nominal) - nominal.to_theta()  # type: ignore[attr-defined]
    assert np.abs(hidden).max() > 1e-3
    assert np.abs(error).max() <= 1e-10, dict(zip(found.parameter_names(), error, strict=True))
    np.testing.assert_allclose(content["targets"], H.apply(c), rtol=0, atol=1e-10)
    assert content["residual_rms"] <= 1e-12
    if tracker:
        G, _ = chain_gauge_transforms(truth, nominal)
        want = tb.compose(G.inverse())
        got = transform_from_dict(content["base_in_tracker"], "result", "base_in_tracker")
        np.testing.assert_allclose(got.position, want.position, rtol=0, atol=1e-10)
        np.testing.assert_allclose(got.rotation, want.rotation, rtol=0, atol=1e-10)
    else:
        assert "base_in_tracker" not in content


@pytest.mark.parametrize("kind", ["pus", "rss"])
@pytest.mark.parametrize("tracker", [False, True])
def test_chain_point_jacobian_matches_central_differences(kind: str, tracker: bool) -> None:
    """Every column (theta in the chart, the tracker, the targets) and the actuator lever
    dy/dq against central differences of the residuals."""
    rng = np.random.default_rng(5)
    nominal = NOMINALS[(kind, 60 if kind == "pus" else 66)]
    c = reflectors(nominal, 2, rng)
    m = measure(perturbed(nominal, 3), c, tracker_at(True), 6, rng)
    est = ChainPointEstimate(perturbed(nominal, 4), tracker_at(True) if tracker else None, c + 1e-3)
    obs = ChainPointObservations(nominal, m, NOISE, c, tracker)
    lin = obs.linearise(est)
    h = 1e-6
    P = lin.jacobian.shape[-1]
    fd = np.empty_like(lin.jacobian)
    for j in range(P):
        e = np.zeros(P)
        e[j] = h
        r = [obs.linearise(obs.update(est, s * e)).residuals for s in (1.0, -1.0)]
        fd[..., j] = (r[0] - r[1]) / (2 * h)
    # h^2 |r'''| / 6 ~ 1e-12 plus the forward kinematics' tolerance (1e-13 m) over h:
    # ~1e-7 at worst; a wrong sign or lever arm is O(1).
    np.testing.assert_allclose(lin.jacobian, fd, rtol=0, atol=1e-6)
    lever = np.empty_like(lin.encoder_lever)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        shifted = [
            ChainPointObservations(
                nominal, PointMeasurements(m.points, m.encoders + s * dq), NOISE, c, tracker
            )
            for s in (1.0, -1.0)
        ]
        r = [o.linearise(est).residuals for o in shifted]
        lever[..., i] = -(r[0] - r[1]) / (2 * h)
    np.testing.assert_allclose(lin.encoder_lever, lever, rtol=0, atol=1e-6)
    # An additive chain length is the rod length's column (r = l - |d| for both kinds).
    rods = [nominal.parameter_names().index(f"l_{i + 1}") for i in range(6)]
    np.testing.assert_allclose(
        obs.leg_jacobian(est, lin), lin.jacobian[..., rods], rtol=1e-9, atol=1e-12
    )


def test_ups_chains_give_the_ups_point_numbers() -> None:
    """UPS legs through the chain interface: point_linearise's residuals, Jacobian and
    whitening to round-off (dr/dx = -J_x, dr/dq = s)."""
    rng = np.random.default_rng(9)
    design = default_design()
    chains = UpsChains(design, 48)
    c = reflectors(chains, 2, rng)
    tb = tracker_at(True)
    p, R = chain_poses(chains, 8, rng)
    q = chains.inverse_kinematics(p, R) + rng.normal(0.0, 1e-4, (8, 6))
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    m = PointMeasurements(y, q)
    a = point_linearise(design, c, tb, m, 48, NOISE)
    b = chain_point_linearise(chains, c, tb, m, NOISE)
    for name in ("residuals", "jacobian", "cholesky", "whitened", "encoder_lever"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("kind", "model", "tracker"), [("pus", 54, False), ("rss", 66, True)])
def test_monte_carlo_errors_match_the_reported_std(kind: str, model: int, tracker: bool) -> None:
    """Over seeded trials the errors' Mahalanobis distance in the reported (gauge-fixed)
    covariance is chi-square(model - gauge) per trial: the sum lies in chi-square(T dof)
    at 1e-3 two-sided, and the z-score RMS over all parameters and trials is near 1.
    At 1 um the second-order bias of the weakly determined unit vectors
    (tests/estimation/test_chain_identification.py) is far below the std."""
    noise = PointNoise(1e-6, 0.0, 1e-7 if kind == "pus" else 1e-6)
    nominal = NOMINALS[(kind, model)]
    truth = perturbed(nominal, 3)
    rng = np.random.default_rng([23, model])
    c, tb = reflectors(nominal, 3, rng), tracker_at(tracker)
    true_g, _ = truth_in_gauge(truth, nominal, tracker)
    dof_trial = model - (12 if tracker else 6)
    trials, d2, z = 20, 0.0, []
    for t in range(trials):
        m = measure(truth, c, tb, 40, np.random.default_rng([29, t]), noise)
        obs = ChainPointObservations(nominal, m, noise, c, tracker)
        result = identify(obs, SolverOptions())
        found = chains_of(result.design, model)
        error = found.theta_in_chart(nominal) - true_g.theta_in_chart(nominal)  # type: ignore[attr-defined]
        pinv = np.linalg.pinv(result.covariance, rcond=1e-12, hermitian=True)
        d2 += float(error @ pinv @ error)
        z.append(error / result.parameter_std)
    dof = trials * dof_trial
    assert chi2.ppf(5e-4, dof) <= d2 <= chi2.ppf(1 - 5e-4, dof), d2 / dof
    z_rms = float(np.sqrt(np.mean(np.square(z))))
    # Over correlated parameters the mean z^2 of 20 trials has an sd below sqrt(2 / 20).
    assert abs(z_rms**2 - 1.0) <= 4 * np.sqrt(2 / trials), z_rms


def test_validate_and_register_a_later_point_campaign(tmp_path: Path) -> None:
    """calib validate (before / after, tracker re-registered to each) and calib register
    on a PUS result identified from points."""
    rng = np.random.default_rng(31)
    nominal = NOMINALS[("pus", 60)]
    truth = perturbed(nominal, 7)
    c, tb = reflectors(nominal, 3, rng), tracker_at(True)
    write_campaign(
        tmp_path, nominal, c + rng.normal(0.0, 3e-3, c.shape), measure(truth, c, tb, 40, rng)
    )
    later = tracker_at(True).compose(
        Transform(np.array([0.2, 0.1, 0.0]), rotvec_to_matrix(np.array([0.0, 0.0, 0.3])))
    )
    write_point_csv(measure(truth, c, later, 20, rng), tmp_path / "held.csv")
    assert identify_files(tmp_path, 60, "tracker")[0] == 0
    noise = ("--noise-pos", "1e-6", "--noise-enc", "0")
    code, _, err = run_main(
        calib_main, "validate", "--geometry", str(tmp_path / "result.json"),
        "--measurements", str(tmp_path / "held.csv"), "--nominal", str(tmp_path / "nominal.json"),
        "--frame", "tracker", "--out", str(tmp_path / "validation.json"), *noise,
    )  # fmt: skip
    assert code == 0, err
    report = json.loads((tmp_path / "validation.json").read_text())
    assert report["after"]["point_rms_m"] <= 1e-12  # noise-free: the truth to round-off
    assert report["before"]["point_rms_m"] >= 1e-4  # the nominal misses by the hidden errors
    code, _, err = run_main(
        calib_main, "register", "--geometry", str(tmp_path / "result.json"),
        "--measurements", str(tmp_path / "held.csv"), "--out", str(tmp_path / "again.json"),
        *noise,
    )  # fmt: skip
    assert code == 0, err
    again = json.loads((tmp_path / "again.json").read_text())
    G, _ = chain_gauge_transforms(truth, nominal)
    want = later.compose(G.inverse())
    got = transform_from_dict(again["base_in_tracker"], "again", "base_in_tracker")
    np.testing.assert_allclose(got.position, want.position, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got.rotation, want.rotation, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    ("model", "extra", "poses", "message"),
    [
        (54, ("--method", "paper"), 40, "method: 'paper' needs full poses"),
        (54, ("--terms", "thermal"), 40, "--terms on a PUS machine: not supported yet"),
        (66, (), 40, "model: 66 does not fit the nominal's architecture PUS"),
        (
            54,
            (),
            3,
            "cannot identify model 54 with 1 target(s) in the tracker frame; measure at least 17",
        ),
    ],
)
def test_chain_point_refusals_name_the_cause(
    model: int, extra: tuple[str, ...], poses: int, message: str, tmp_path: Path
) -> None:
    rng = np.random.default_rng(37)
    nominal = NOMINALS[("pus", 54)]
    c = reflectors(nominal, 1, rng)
    write_campaign(tmp_path, nominal, c, measure(nominal, c, tracker_at(True), poses, rng))
    code, _, err = identify_files(tmp_path, model, "tracker", *extra)
    assert code == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "result.json").exists()


def _noisy_files(tmp_path: Path, kind: str, noise: PointNoise, blunder: int | None = None) -> None:
    """A noisy 3-reflector campaign in the tracker frame; `blunder`: that pose's first
    reflector 1 mm off in z."""
    model = 54 if kind == "pus" else 66
    rng = np.random.default_rng([41, model])
    nominal = NOMINALS[(kind, model)]
    c = reflectors(nominal, 3, rng)
    m = measure(perturbed(nominal, 7), c, tracker_at(True), 60, rng, noise)
    if blunder is not None:
        points = m.points.copy()
        points[blunder, 0, 2] += 1e-3
        m = PointMeasurements(points, m.encoders)
    write_campaign(tmp_path, nominal, c + rng.normal(0.0, 3e-3, c.shape), m)


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_noise_estimate_finds_the_point_noise(kind: str, tmp_path: Path) -> None:
    """REML of the point and actuator components: the point sigma within 4 of its
    standard errors (60 poses x 9 coordinates: ~3 %), the result's adequacy not tested."""
    encoder = 2e-6 if kind == "pus" else 2e-5  # m of carriage, rad of motor
    _noisy_files(tmp_path, kind, PointNoise(5e-6, 0.0, encoder))
    code, text, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "nominal.json"),
        "--measurements", str(tmp_path / "cal.csv"), "--out", str(tmp_path / "result.json"),
        "--model", "54" if kind == "pus" else "66", "--frame", "tracker", "--noise", "estimate",
    )  # fmt: skip
    assert code == 0, err
    assert "noise estimated from the residuals (REML variance components): point" in text
    assert ("urad" if kind == "rss" else "encoder") in text
    content = json.loads((tmp_path / "result.json").read_text())
    assert content["noise_origin"] == "estimated"
    assert content["adequacy"]["tested"] is False
    assert abs(content["point_noise"]["sigma_point"] - 5e-6) <= 0.12 * 5e-6, text


def test_gls_robust_names_a_blunder_on_a_chain_machine(tmp_path: Path) -> None:
    """One reflector reading 1 mm off: plain GLS fails the adequacy test, gls-robust
    rejects that pose by its line and the kept poses fit."""
    _noisy_files(tmp_path, "pus", NOISE, blunder=17)
    found = {}
    for method in ("gls", "gls-robust"):
        out = tmp_path / f"{method}.json"
        code, _, err = run_main(
            calib_main, "identify", "--nominal", str(tmp_path / "nominal.json"),
            "--measurements", str(tmp_path / "cal.csv"), "--out", str(out), "--model", "54",
            "--frame", "tracker", "--noise-pos", "1e-5", "--noise-enc", "1e-6",
            "--method", method,
        )  # fmt: skip
        assert code == 0, err
        found[method] = json.loads(out.read_text())
    assert found["gls"]["adequacy"]["passed"] is False
    assert found["gls-robust"]["outlier_lines"] == [19]  # header line 1, first pose line 2
    assert found["gls-robust"]["adequacy"]["passed"] is True


def test_a_missing_drive_scale_fails_the_adequacy_test_and_names_model_60(tmp_path: Path) -> None:
    """Point data of a PUS machine whose carriages travel 1 % more than read, identified
    without the drive scales (model 54): the adequacy test fails and its advice names
    --model 60; with model 60 the same data fit."""
    rng = np.random.default_rng(43)
    scaled = NOMINALS[("pus", 60)]
    truth = scaled.with_theta(scaled.to_theta() + np.r_[np.zeros(54), np.full(6, 0.01)])
    c = reflectors(scaled, 3, rng)
    m = measure(truth, c, tracker_at(True), 60, rng, PointNoise(10e-6, 0.0, 0.0))
    write_campaign(tmp_path, NOMINALS[("pus", 54)], c, m)
    noise = ("--noise-pos", "1e-5", "--noise-enc", "0")
    fits = {}
    for model in ("54", "60"):
        out = tmp_path / f"{model}.json"
        code, _, err = run_main(
            calib_main, "identify", "--nominal", str(tmp_path / "nominal.json"),
            "--measurements", str(tmp_path / "cal.csv"), "--out", str(out), "--model", model,
            "--frame", "tracker", *noise,
        )  # fmt: skip
        assert code == 0, err
        fits[model] = (json.loads(out.read_text()), err)
    assert fits["54"][0]["adequacy"]["passed"] is False
    assert "--model 60 (drive scales)" in fits["54"][1]
    assert fits["60"][0]["adequacy"]["passed"] is True and not fits["60"][1]


@pytest.mark.parametrize("tracker", [False, True])
def test_ups_chains_identify_as_the_ups_point_model(tracker: bool) -> None:
    """GLS on noisy point data of a UPS machine through the chain point model (the generic
    ChainSet path, its gauge by calib.estimation.chain_gauge) and through PointObservations:
    the same parameters, targets and std to round-off (measured 1e-13)."""
    rng = np.random.default_rng(47)
    chains = UpsChains(default_design(), 48)
    truth = perturbed(chains, 5)
    c = reflectors(chains, 3, rng)
    m = measure(truth, c, tracker_at(tracker), 60, rng, NOISE)
    ups = identify(PointObservations(chains.design, m, 48, NOISE, c, tracker), SolverOptions())
    generic = identify(ChainPointObservations(chains, m, NOISE, c, tracker), SolverOptions())
    np.testing.assert_allclose(generic.theta, ups.theta, rtol=0, atol=1e-11)
    assert generic.targets is not None and ups.targets is not None
    np.testing.assert_allclose(generic.targets, ups.targets, rtol=0, atol=1e-11)
    np.testing.assert_allclose(generic.parameter_std, ups.parameter_std, rtol=1e-9)
