"""Point trackers on PUS and RSS machines (calib.estimation.chain_points): noise-free
campaigns (tests.chain_point_data) identified through `calib identify` (the one procedure)
in both frames to the noise-free floor; the point Jacobian against central differences;
UPS chains through the generic path give the UPS point model's numbers; a Monte Carlo
against the reported std."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from calib.estimation.chain_gauge import chain_gauge_transforms
from calib.estimation.chain_points import ChainPointEstimate, ChainPointObservations
from calib.estimation.core import identify
from calib.estimation.paper import SolverOptions
from calib.estimation.point_forward import chain_point_linearise, point_linearise
from calib.estimation.point_problem import PointObservations
from calib.files.chain_json import read_chain_design
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.frames import transform_from_dict
from calib.observations.points import PointMeasurements, PointNoise
from tests.chain_point_data import (
    NOISE,
    NOMINALS,
    identify_files,
    measure,
    reflectors,
    tracker_at,
    truth_in_gauge,
    write_campaign,
)
from tests.chain_sets import chain_poses, perturbed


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
    """Every column (theta in the chart, the tracker, the targets), the actuator lever
    dy/dq and the leg Jacobian (an additive actuator offset) against central differences
    of the residuals."""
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
    # The terms' additive actuator offset, through linearise's own leg_offset.
    offset = np.empty_like(lin.encoder_lever)
    for i in range(6):
        e = np.zeros((len(m), 6))
        e[:, i] = h
        r = [obs.linearise(est, None, s * e).residuals for s in (1.0, -1.0)]
        offset[..., i] = (r[0] - r[1]) / (2 * h)
    np.testing.assert_allclose(obs.leg_jacobian(est, lin), offset, rtol=0, atol=1e-6)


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
