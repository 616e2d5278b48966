"""Thermal and backlash terms on PUS and RSS machines (`calib identify --terms` with model
54/60/66): the terms are additive actuator offsets (m or rad per K, per approach
direction) through the chain's dr/dq; noise-free data give back every parameter and
coefficient, the result file carries them, and validate applies them to held-out data."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import pytest

import calib
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.mechanism.terms import Covariates
from calib.observations.poses import Measurements
from tests.chain_sets import HIDDEN_FRAMES, chain_poses, in_tracker_frame, perturbed

GIVEN = calib.Noise(1e-5, 5e-5, 1e-6)
# Per leg, of the size a PUS carriage (m) or an RSS motor (rad, over a ~0.1 m crank)
# shows: 5-15 um/K and 5-30 um of backlash.
UNIT = {"PUS": 1.0, "RSS": 10.0}


def _campaign(
    true: ChainSet, thermal: np.ndarray, backlash: np.ndarray, n: int, seed: int
) -> Measurements:
    """Noise-free readings q' with q' + c_T (T - 20) + c_b d = IK_true: a 4 K warm-up along
    the rows and random approach directions."""
    rng = np.random.default_rng(seed)
    p, R = chain_poses(true, n, rng)
    T = np.repeat((20.0 + 4.0 * (1.0 - np.exp(-np.arange(n) / (n / 3))))[:, None], 6, 1)
    d = rng.choice([-1.0, 1.0], (n, 6))
    q = true.inverse_kinematics(p, R) - thermal * (T - 20.0) - backlash * d
    return Measurements(p, matrix_to_quat(R), q, covariates=Covariates(T, d))


@pytest.mark.parametrize(("kind", "model"), [("pus", 60), ("rss", 66)])
@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_noise_free_terms_come_back_and_validate_applies_them(
    kind: str, model: int, frame: str, tmp_path: Path
) -> None:
    design = default_pus_design() if kind == "pus" else rss_design()
    nominal = chains_of(design, model)
    true = perturbed(nominal, 6)
    rng = np.random.default_rng(2)
    unit = UNIT[nominal.architecture]
    thermal, backlash = rng.uniform(5e-6, 15e-6, 6) * unit, rng.uniform(5e-6, 30e-6, 6) * unit
    m = _campaign(true, thermal, backlash, 60, 3)
    held = _campaign(true, thermal, backlash, 25, 4)
    if frame == "tracker":
        m, held = in_tracker_frame(m, HIDDEN_FRAMES), in_tracker_frame(held, HIDDEN_FRAMES)
    result = calib.identify(
        design, m, model=model, frame=frame, noise=GIVEN, terms="thermal,backlash"
    )
    content = result.content
    assert content["terms"] == ["thermal", "backlash"]
    # Round-off of exact data: the coefficients are a few 1e-5 (m or rad).
    assert np.abs(np.array(content["leg_thermal"]) - thermal).max() <= 1e-12 * unit
    assert np.abs(np.array(content["leg_backlash"]) - backlash).max() <= 1e-12 * unit
    assert len(content["parameter_std"]) == model + 12
    if frame == "base":
        found = chains_of(result.design.geometry, model)
        error = found.theta_in_chart(nominal) - true.theta_in_chart(nominal)  # type: ignore[attr-defined]
        assert np.abs(error).max() <= 1e-9
    assert not any(w.code.name == "MISSING_TERM" for w in result.warnings)
    result.to_json(tmp_path / "r.json")
    again = calib.read_result(tmp_path / "r.json")
    report = calib.validate(again, held, nominal=design, frame=frame, noise=GIVEN)
    after, before = report.content["after"], report.content["before"]
    assert after["leg_rms_all_m"] <= 1e-10, after
    assert before["leg_rms_all_m"] > 1e-5
    if frame == "tracker":  # the tracker moved: register applies the terms too
        moved = calib.register(again, held, noise=GIVEN)
        assert moved.content["registration"]["residual_rms"] <= 1e-10


def test_monte_carlo_term_errors_match_the_reported_std() -> None:
    """Noisy PUS campaigns (2 um, 10 urad, 0.2 um: where the first-order theory holds, as
    the geometry's Monte Carlo): the z-scores of the 12 coefficients over 30 trials have
    an RMS near 1 (chi-square(30): 0.6..1.45 holds each of them at < 1e-3 together)."""
    design = default_pus_design()
    nominal = chains_of(design, 60)
    true = perturbed(nominal, 6)
    rng = np.random.default_rng(2)
    thermal, backlash = rng.uniform(5e-6, 15e-6, 6), rng.uniform(5e-6, 30e-6, 6)
    sigma = 2e-6
    z = []
    for k in range(30):
        exact = _campaign(true, thermal, backlash, 60, 100 + k)
        noise_rng = np.random.default_rng([5, k])
        n = len(exact)
        R = rotvec_to_matrix(noise_rng.normal(0.0, 5 * sigma, (n, 3))) @ exact.rotations
        m = Measurements(
            exact.positions + noise_rng.normal(0.0, sigma, (n, 3)), matrix_to_quat(R),
            exact.encoders + noise_rng.normal(0.0, 0.1 * sigma, (n, 6)),
            covariates=exact.covariates,
        )  # fmt: skip
        result = calib.identify(
            design, m, model=60, noise=calib.Noise(sigma, 5 * sigma, 0.1 * sigma),
            terms="thermal,backlash",
        )  # fmt: skip
        c = result.content
        found = np.concatenate([c["leg_thermal"], c["leg_backlash"]])
        std = np.array(c["parameter_std"][60:])
        z.append((found - np.concatenate([thermal, backlash])) / std)
    z_rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((z_rms > 0.6) & (z_rms < 1.45)), z_rms


@pytest.mark.parametrize(
    ("method", "noise"),
    [("gls-robust", GIVEN), ("gls", "estimate"), ("gls", None)],
)
def test_every_method_and_noise_source_takes_the_terms_in_the_tracker_frame(
    method: str, noise: calib.Noise | Literal["estimate"] | None
) -> None:
    """gls-robust, `--noise estimate` and assumed noise with the terms on noisy PUS data
    (10 um, 50 urad, 1 um) seen by a tracker in the room: the coefficients within 4.5 of
    their std (a chance of ~1e-4 for 12 normal errors)."""
    design = default_pus_design()
    true = perturbed(chains_of(design, 60), 6)
    rng = np.random.default_rng(2)
    thermal, backlash = rng.uniform(5e-6, 15e-6, 6), rng.uniform(5e-6, 30e-6, 6)
    exact = _campaign(true, thermal, backlash, 80, 9)
    noise_rng, n = np.random.default_rng(1), len(exact)
    R = rotvec_to_matrix(noise_rng.normal(0.0, 5e-5, (n, 3))) @ exact.rotations
    m = Measurements(
        exact.positions + noise_rng.normal(0.0, 1e-5, (n, 3)), matrix_to_quat(R),
        exact.encoders + noise_rng.normal(0.0, 1e-6, (n, 6)), covariates=exact.covariates,
    )  # fmt: skip
    result = calib.identify(
        design, in_tracker_frame(m, HIDDEN_FRAMES), model=60, frame="tracker", method=method,
        noise=noise, terms="thermal,backlash",
    )  # fmt: skip
    c = result.content
    found = np.concatenate([c["leg_thermal"], c["leg_backlash"]])
    z = (found - np.concatenate([thermal, backlash])) / np.array(c["parameter_std"][60:])
    assert np.abs(z).max() < 4.5, z
    origin = "assumed" if noise is None else "estimated" if noise == "estimate" else "given"
    assert c["noise_origin"] == origin
