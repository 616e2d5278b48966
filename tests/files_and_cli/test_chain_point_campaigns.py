"""Point campaigns of PUS and RSS machines through the command line: validate and register
a later campaign, the noise estimated, gls-robust naming a blunder, a missing drive scale
named by the adequacy test's advice, and the refusals by name."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main as calib_main
from calib.estimation.chain_gauge import chain_gauge_transforms
from calib.mechanism.frames import Transform, transform_from_dict
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from tests.chain_campaigns import run_main
from tests.chain_point_data import (
    NOISE,
    NOMINALS,
    identify_files,
    measure,
    reflectors,
    tracker_at,
    write_campaign,
)
from tests.chain_sets import perturbed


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
        (54, ("--terms", "compliance"), 40, "--terms compliance on a PUS machine: not supported"),
        (54, ("--terms", "thermal"), 40, "--terms thermal needs a column temp"),
        (54, ("--terms", "backlash", "--method", "paper"), 40, "method: 'paper' needs full poses"),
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
    assert fits["60"][0]["adequacy"]["passed"] is True
    # Model 60 fits; its only warning says the first-order std of these weakly determined
    # joints (60 poses in a small box) are optimistic.
    lines = fits["60"][1].splitlines()
    assert lines and all(line.startswith("warning: the std are optimistic") for line in lines)
