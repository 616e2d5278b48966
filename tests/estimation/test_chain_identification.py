"""PUS and RSS machines identified through the one core (`calib identify --model 54|60|66`):
noise-free bench data give back every hidden parameter, GLS std match a Monte Carlo,
UPS through the chain observation model has problem.linearise's numbers, the result file
reads back, and a model of another architecture is a one-line error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

import calib
from bench.cli import main as bench_main
from calib.cli.main import main as calib_main
from calib.errors import InputError
from calib.estimation.chain_gauge import chain_gauge_transforms, chains_in_gauge
from calib.estimation.chain_model import ChainEstimate, ChainObservations, chain_linearise
from calib.estimation.core import identify
from calib.estimation.gauge import frames_in_gauge
from calib.estimation.paper import SolverOptions
from calib.estimation.problem import linearise
from calib.files.chain_json import read_chain_design
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.frames import transform_from_dict
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements, read_csv, write_csv
from calib.statistics.fisher import gauge_fixed_bound
from calib.warning_records import WarningCode
from tests.chain_campaigns import measure_chain, run_main
from tests.chain_sets import (
    HIDDEN_FRAMES,
    chain_poses,
    in_tracker_frame,
    noisy_measurements,
    perturbed,
)


@pytest.mark.parametrize(
    ("kind", "model", "extra", "method"),
    [
        ("pus", 54, (), "gls"),
        ("pus", 60, ("--scale-error", "1e-3"), "gls"),
        ("rss", 66, (), "gls"),
        ("pus", 60, ("--scale-error", "1e-3"), "paper"),
        ("rss", 66, (), "paper"),
        ("rss", 66, (), "gls-robust"),
    ],
)
def test_noise_free_bench_data_give_back_every_hidden_parameter(
    kind: str, model: int, extra: tuple[str, ...], method: str, tmp_path: Path
) -> None:
    """From the files alone, through the command line: every parameter to 1e-9 (m, rad)."""
    csv = measure_chain(tmp_path, kind, *extra)
    out = tmp_path / "result.json"
    code, text, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "m.nominal.json"),
        "--measurements", str(csv), "--out", str(out), "--model", str(model),
        "--method", method,
    )  # fmt: skip
    assert code == 0, err
    assert f"identified {model} parameters ({method})" in text
    content = json.loads(out.read_text())
    assert content["architecture"] == kind.upper() and content["model"] == model
    assert len(content["parameter_std"]) == model
    nominal = chains_of(read_chain_design(tmp_path / "m.nominal.json"), model)
    true = chains_of(read_chain_design(tmp_path / "m.truth.json"), model)
    found = chains_of(read_chain_design(out), model)
    assert isinstance(found, PusChains | RssChains)
    assert isinstance(true, PusChains | RssChains)
    error = found.theta_in_chart(nominal) - true.theta_in_chart(nominal)  # type: ignore[arg-type,operator]
    hidden = true.theta_in_chart(nominal) - nominal.to_theta()  # type: ignore[arg-type]
    assert np.abs(hidden).max() > 1e-4  # the bench hid errors to find
    assert np.abs(error).max() <= 1e-9, dict(zip(found.parameter_names(), error, strict=True))
    assert content["residual_rms"] <= 1e-12


@pytest.mark.parametrize(("kind", "model"), [("pus", 60), ("rss", 66)])
def test_tracker_frame_gives_back_the_truth_in_the_gauge(
    kind: str, model: int, tmp_path: Path
) -> None:
    """Noise-free bench poses seen by a tracker standing in the room: the parameters and
    both frames to 1e-9 of the truth in the gauge (b_i fitted to the nominal's, a_i too;
    rail directions and motor axes turned with the base)."""
    csv = (
        measure_chain(tmp_path, kind, "--scale-error", "1e-3")
        if kind == "pus"
        else measure_chain(tmp_path, kind)
    )
    write_csv(in_tracker_frame(read_csv(csv), HIDDEN_FRAMES), tmp_path / "t.csv")
    out = tmp_path / "result.json"
    code, _, err = run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "m.nominal.json"),
        "--measurements", str(tmp_path / "t.csv"), "--out", str(out), "--model", str(model),
        "--frame", "tracker", "--noise-pos", "1e-5", "--noise-rot", "5e-5", "--noise-enc",
        "1e-6",
    )  # fmt: skip
    assert code == 0, err
    content = json.loads(out.read_text())
    assert content["frame"] == "tracker" and content["architecture"] == kind.upper()
    nominal = chains_of(read_chain_design(tmp_path / "m.nominal.json"), model)
    true = chains_of(read_chain_design(tmp_path / "m.truth.json"), model)
    G, H = chain_gauge_transforms(true, nominal)
    true_gauge = chains_in_gauge(true, G, H)
    frames = frames_in_gauge(HIDDEN_FRAMES, G, H)
    found = chains_of(read_chain_design(out), model)
    error = found.theta_in_chart(nominal) - true_gauge.theta_in_chart(nominal)  # type: ignore[attr-defined]
    assert np.abs(error).max() <= 1e-9, dict(zip(found.parameter_names(), error, strict=True))
    for key, truth in (("base_in_tracker", frames.base_in_tracker),
                       ("marker_in_platform", frames.marker_in_platform)):  # fmt: skip
        got = transform_from_dict(content[key], "result", key)
        assert np.abs(got.position - truth.position).max() <= 1e-9
        assert np.abs(got.rotation - truth.rotation).max() <= 1e-9
    # Not a pure relabelling: the gauge moved the truth by the hidden base error.
    assert np.abs(true_gauge.to_theta() - true.theta_in_chart(true_gauge)).max() > 1e-6  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("nominal", "sigma"),
    [(PusChains(default_pus_design(), 60), 2e-6), (RssChains(rss_design()), 2e-7)],
)
def test_monte_carlo_errors_match_the_reported_std(nominal: ChainSet, sigma: float) -> None:
    """Over seeded trials, the Mahalanobis distance of the errors in the reported
    covariance is chi-square(P) per trial: their sum lies inside chi-square(T P) at 1e-3
    (two-sided); the z-score RMS of every parameter is near 1.

    The bound is first-order theory, and it holds here at sigma (m; 5 sigma rad, 0.1
    sigma encoders). On these small pose sets (+-7 % of the size) the rail directions
    and motor axes are weakly determined (std of mrad), and their second-order effect
    biases the best-determined rod-length combinations: measured d2 / P = 1.4 (PUS) at
    10 um / 50 urad and 3.4 (RSS) at 2 um / 10 urad, the bias growing as sigma^2."""
    noise = PoseNoise(sigma, 5 * sigma, 0.1 * sigma)
    true = perturbed(nominal, 3)
    trials, d2, z = 40, 0.0, []
    for k in range(trials):
        m = noisy_measurements(true, 60, noise, np.random.default_rng([7, k]))
        result = identify(ChainObservations(nominal, m, noise), SolverOptions())
        found = chains_of(result.design, nominal.model)
        error = found.theta_in_chart(nominal) - true.theta_in_chart(nominal)  # type: ignore[attr-defined]
        d2 += float(error @ np.linalg.solve(result.covariance, error))
        z.append(error / result.parameter_std)
    dof = trials * nominal.model
    assert chi2.ppf(5e-4, dof) <= d2 <= chi2.ppf(1 - 5e-4, dof), d2 / dof
    z_rms = np.sqrt(np.mean(np.square(z), axis=0))
    # A chi-square(40) RMS: 0.6..1.45 holds each of 66 parameters at < 1e-3 together.
    assert np.all((z_rms > 0.6) & (z_rms < 1.45)), z_rms


def test_ups_through_the_chain_model_has_the_pose_model_numbers() -> None:
    """UPS chains (ik's functions behind the interface) give problem.linearise's residuals,
    whitening and whitened Jacobian to round-off."""
    design = default_design()
    chains = perturbed(UpsChains(design, 48), 2)
    rng = np.random.default_rng(11)
    m = noisy_measurements(chains, 30, PoseNoise(1e-5, 5e-5, 1e-6), rng)
    noise = PoseNoise(1e-5, 5e-5, 1e-6)
    generic = chain_linearise(UpsChains(design, 48), m, noise)
    special = linearise(design, m, 48, noise)
    np.testing.assert_allclose(generic.residuals, special.residuals, rtol=0, atol=1e-15)
    np.testing.assert_allclose(generic.whitened, special.whitened, rtol=1e-12, atol=1e-9)
    scale = np.abs(special.whitened_jacobian).max()
    np.testing.assert_allclose(
        generic.whitened_jacobian, special.whitened_jacobian, rtol=0, atol=1e-12 * scale
    )
    np.testing.assert_allclose(generic.cofactors(), special.cofactors(), rtol=0, atol=1e-15)


def test_result_reads_back_and_identifies_again(tmp_path: Path) -> None:
    """The result JSON is a geometry of its architecture with checked result fields."""
    csv = measure_chain(tmp_path, "rss")
    data = calib.read_measurements(csv)
    result = calib.identify(calib.read_design(tmp_path / "m.nominal.json"), data, model=66)
    result.to_json(tmp_path / "r.json")
    back = calib.read_result(tmp_path / "r.json")
    assert back.content == json.loads((tmp_path / "r.json").read_text())
    assert isinstance(back.design.geometry, type(result.design.geometry))
    again = calib.identify(back.design, data, model=66)  # a result as the next nominal
    assert again.content["iterations"] <= 2
    broken = dict(back.content, model=60)
    (tmp_path / "bad.json").write_text(json.dumps(broken))
    with pytest.raises(InputError, match=r"bad.json: field model: expected 66 \(architecture"):
        calib.read_result(tmp_path / "bad.json")


def _noisy_campaign(tmp_path: Path, kind: str) -> Path:
    csv = tmp_path / "n.csv"
    code, _, err = run_main(
        bench_main, "measure", "--architecture", kind, "--out", str(csv), "--poses", "80",
        "--seed", "3", "--noise-pos", "1e-5", "--noise-rot", "5e-5", "--noise-enc", "1e-6",
    )  # fmt: skip
    assert code == 0, err
    return csv


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_noise_estimate_finds_the_bench_tracker_noise(kind: str, tmp_path: Path) -> None:
    """REML on the chain model's components: the bench's tracker sigmas within 4 of
    their standard errors."""
    csv = _noisy_campaign(tmp_path, kind)
    data = calib.read_measurements(csv)
    nominal = calib.read_design(tmp_path / "n.nominal.json")
    result = calib.identify(nominal, data, model=54 if kind == "pus" else 66, noise="estimate")
    assert result.content["noise_origin"] == "estimated"
    assert result.content["adequacy"]["tested"] is False
    found = result.identification
    assert found is not None and found.noise is not None
    estimated = (found.noise.sigma_position, found.noise.sigma_rotation)
    text = result.summary.splitlines()[0]
    assert "noise estimated from the residuals" in text, text
    for value, truth in zip(estimated, (1e-5, 5e-5), strict=True):
        assert abs(value - truth) <= 0.25 * truth, text  # 4 standard errors of ~6 %


def test_gls_robust_rejects_a_blunder_on_a_pus_machine(tmp_path: Path) -> None:
    """One pose's position off by 1 mm: gls-robust names its line, plain GLS fails the
    adequacy test; the kept poses fit."""
    csv = _noisy_campaign(tmp_path, "pus")
    m = read_csv(csv)
    positions = m.positions.copy()
    positions[17, 2] += 1e-3
    write_csv(Measurements(positions, m.quaternions, m.encoders, m.metadata), csv)
    data = calib.read_measurements(csv)
    nominal = calib.read_design(tmp_path / "n.nominal.json")
    plain = calib.identify(nominal, data, model=54)
    assert plain.content["adequacy"]["passed"] is False
    robust = calib.identify(nominal, data, model=54, method="gls-robust")
    assert robust.content["outlier_lines"] == [19]  # header line 1, first pose line 2
    assert robust.content["adequacy"]["passed"] is True


@pytest.mark.parametrize(("kind", "model", "frame"), [("pus", 60, "base"), ("rss", 66, "tracker")])
def test_validate_a_chain_result_on_held_out_poses(
    kind: str, model: int, frame: str, tmp_path: Path
) -> None:
    """`calib validate` of the result on fresh poses of the same machine: before, the
    hidden errors; after, round-off (in the tracker frame, frames registered to each)."""
    csv = measure_chain(tmp_path, kind)
    nominal = calib.read_design(tmp_path / "m.nominal.json")
    result = calib.identify(nominal, calib.read_measurements(csv), model=model)
    true = chains_of(read_chain_design(tmp_path / "m.truth.json"), model)
    p, R = chain_poses(true, 25, np.random.default_rng(9))
    held = Measurements(p, matrix_to_quat(R), true.inverse_kinematics(p, R))
    if frame == "tracker":
        held = in_tracker_frame(held, HIDDEN_FRAMES)
    noise = calib.Noise(1e-5, 5e-5, 1e-6)
    report = calib.validate(result, held, nominal, frame, noise)
    content = report.content
    assert content["before"]["leg_rms_all_m"] > 1e-5  # frames registered take up a part
    assert content["after"]["leg_rms_all_m"] <= 1e-12
    assert max(content["after"]["pose_max_abs"].values()) <= 1e-9
    assert ("base_in_tracker" in content["after"]) == (frame == "tracker")


def test_validate_refuses_a_nominal_of_another_architecture(tmp_path: Path) -> None:
    csv = measure_chain(tmp_path, "pus")
    data = calib.read_measurements(csv)
    result = calib.identify(calib.read_design(tmp_path / "m.nominal.json"), data, model=54)
    with pytest.raises(InputError, match="--nominal: its architecture UPS is not the result's PUS"):
        calib.validate(result, data, default_design())


def test_register_a_later_campaign_of_a_chain_machine(tmp_path: Path) -> None:
    """`calib register`: a base-frame result, a later tracker-frame campaign of the same
    machine: the hidden frames to 1e-9, the file reads back as the next geometry."""
    csv = measure_chain(tmp_path, "rss")
    data = calib.read_measurements(csv)
    nominal = calib.read_design(tmp_path / "m.nominal.json")
    result = calib.identify(nominal, data, model=66)
    true = chains_of(read_chain_design(tmp_path / "m.truth.json"), 66)
    p, R = chain_poses(true, 25, np.random.default_rng(12))
    later = in_tracker_frame(
        Measurements(p, matrix_to_quat(R), true.inverse_kinematics(p, R)), HIDDEN_FRAMES
    )
    registered = calib.register(result, later, calib.Noise(1e-5, 5e-5, 1e-6))
    content = registered.content
    for key in ("base_in_tracker", "marker_in_platform"):
        got = transform_from_dict(content[key], "result", key)
        truth = getattr(HIDDEN_FRAMES, key)
        assert np.abs(got.position - truth.position).max() <= 1e-9
        assert np.abs(got.rotation - truth.rotation).max() <= 1e-9
    assert content["registration"]["residual_rms"] <= 1e-12
    registered.to_json(tmp_path / "r.json")
    assert calib.read_result(tmp_path / "r.json").content == content


@pytest.mark.parametrize(
    ("nominal", "sigma"),
    [(PusChains(default_pus_design(), 54), 2e-6), (RssChains(rss_design()), 2e-7)],
)
def test_tracker_frame_monte_carlo_matches_the_gauge_fixed_bound(
    nominal: ChainSet, sigma: float
) -> None:
    """Noisy target poses in the tracker frame (the noise on the target pose, as the
    model states it): the errors against the truth in the gauge have z-scores in the
    reported std with RMS near 1, and the reported std is the gauge-fixed Cramer-Rao
    bound at the truth (to the linearisation's accuracy)."""
    noise = PoseNoise(sigma, 5 * sigma, 0.1 * sigma)
    true = perturbed(nominal, 5)
    G, H = chain_gauge_transforms(true, nominal)
    true_gauge = chains_in_gauge(true, G, H)
    truth = true_gauge.theta_in_chart(nominal)  # type: ignore[attr-defined]
    trials, z = 30, []
    for k in range(trials):
        rng = np.random.default_rng([8, k])
        p, R = chain_poses(true, 60, rng)
        exact = in_tracker_frame(
            Measurements(p, matrix_to_quat(R), true.inverse_kinematics(p, R)), HIDDEN_FRAMES
        )
        R_t = rotvec_to_matrix(rng.normal(0.0, noise.sigma_rotation, p.shape)) @ exact.rotations
        m = Measurements(
            exact.positions + rng.normal(0.0, sigma, p.shape), matrix_to_quat(R_t),
            exact.encoders + rng.normal(0.0, noise.sigma_encoder, exact.encoders.shape),
        )  # fmt: skip
        result = identify(ChainObservations(nominal, m, noise, tracker=True), SolverOptions())
        found = chains_of(result.design, nominal.model)
        z.append((found.theta_in_chart(nominal) - truth) / result.parameter_std)  # type: ignore[attr-defined]
        if k == 0:
            at_truth = ChainObservations(nominal, exact, noise, tracker=True)
            frames = frames_in_gauge(HIDDEN_FRAMES, G, H)
            bound = gauge_fixed_bound(at_truth, ChainEstimate(true_gauge, frames))
            np.testing.assert_allclose(result.parameter_std, np.sqrt(np.diag(bound)), rtol=0.05)
    z_rms = np.sqrt(np.mean(np.square(z), axis=0))
    # chi-square(30) RMS: 0.5..1.55 holds each of 66 parameters at < 1e-3 together.
    assert np.all((z_rms > 0.5) & (z_rms < 1.55)), z_rms
    assert 0.85 < float(np.sqrt(np.mean(np.square(z)))) < 1.15


def test_a_missing_drive_scale_is_named(tmp_path: Path) -> None:
    """PUS data with 1 % drive-scale errors fitted without them (model 54): the adequacy
    test fails and its advice names model 60, and so does the per-chain trend test (the
    scale column tested after the model's own columns: the rail-direction columns q n.t
    take up most of a plain line of the residuals in q); with model 60 the data fit."""
    csv = tmp_path / "s.csv"
    code, _, err = run_main(
        bench_main, "measure", "--architecture", "pus", "--out", str(csv), "--poses", "80",
        "--seed", "3", "--noise-pos", "1e-5", "--noise-rot", "5e-5", "--scale-error", "1e-2",
    )  # fmt: skip
    assert code == 0, err
    data = calib.read_measurements(csv)
    nominal = calib.read_design(tmp_path / "s.nominal.json")
    without = calib.identify(nominal, data, model=54)
    texts = " ".join(w.message for w in without.warnings)
    assert without.content["adequacy"]["passed"] is False
    assert "--model 60 (drive scales)" in texts, texts
    trend = [w.message for w in without.warnings if w.code is WarningCode.MODEL_ERROR]
    assert trend and "a drive scale error (try --model 60)" in trend[0], texts
    with_scales = calib.identify(nominal, data, model=60)
    assert with_scales.content["adequacy"]["passed"] is True
    assert not any("follow its actuator" in w.message for w in with_scales.warnings)
