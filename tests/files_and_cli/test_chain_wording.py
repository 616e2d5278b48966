"""`calib validate` and `calib register` of a PUS or RSS result speak of chains: the table's
columns "chain 1".."chain 6" and rows "chain residual RMS", the warnings' "chain
residuals" and the pose that stands out named by its chain. The JSON keys stay those of
DESIGN.md ("leg_rms_m"...)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import calib
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.warning_records import WarningCode
from tests.chain_sets import HIDDEN_FRAMES, in_tracker_frame, noisy_measurements, perturbed

# Tracker 10 um / 50 urad; encoders 1 um (PUS, m) or 1 urad (RSS, rad).
SIGMAS = (1e-5, 5e-5, 1e-6)
BLUNDER_ROW = 4  # a held-out pose 1 mm off along z: CSV line 6 (header line 1)


def _nominal(kind: str) -> ChainSet:
    return PusChains(default_pus_design(), 54) if kind == "pus" else RssChains(rss_design(), 66)


def _with_blunder(m: Measurements) -> Measurements:
    positions = m.positions.copy()
    positions[BLUNDER_ROW, 2] += 1e-3
    return Measurements(positions, m.quaternions, m.encoders, m.metadata)


@pytest.mark.parametrize("kind", ["pus", "rss"])
def test_validate_and_register_of_a_chain_result_name_chains(kind: str, tmp_path: Path) -> None:
    nominal = _nominal(kind)
    true = perturbed(nominal, 3)
    rng = np.random.default_rng(11)
    noise = calib.Noise(*SIGMAS)
    cal = noisy_measurements(true, 40, PoseNoise(*SIGMAS), rng)
    result = calib.identify(nominal.design, cal, model=nominal.model, noise=noise)
    held = _with_blunder(noisy_measurements(true, 20, PoseNoise(*SIGMAS), rng))

    report = calib.validate(result, held, nominal.design, noise=noise)
    lines = report.summary.split("\n")
    assert lines[1].split() == [f"{w}" for i in range(1, 7) for w in ("chain", str(i))] + ["all"]
    assert lines[2].startswith("chain residual RMS [mm] before")
    assert lines[3].startswith("chain residual RMS [mm] after")
    assert "leg" not in report.summary
    # The figures are the pose record's: a noise-level "after" over the 20 poses but the
    # blunder (about 1 mm / sqrt(20 x 6) in the RMS), the hidden mm errors "before".
    after, before = report.content["after"], report.content["before"]
    assert after["leg_rms_all_m"] < 2e-4 < before["leg_rms_all_m"]
    warnings = {w.code: w.message for w in report.warnings}
    assert "the held-out chain residuals are" in warnings[WarningCode.INADEQUATE]
    assert f"line {BLUNDER_ROW + 2} (chain " in warnings[WarningCode.POSE_STANDS_OUT]

    # Register with the geometry taken as exact (no parameter_std): the result's std, as
    # diag(std^2) without their correlations, inflate each pose's allowance in the tracker
    # frame so much on these ill-conditioned chains that no pose could stand out.
    content = {k: v for k, v in result.content.items() if k != "parameter_std"}
    (tmp_path / "exact.json").write_text(json.dumps(content))
    exact = calib.read_result(tmp_path / "exact.json")
    registered = calib.register(exact, in_tracker_frame(held, HIDDEN_FRAMES), noise)
    assert "chain residual RMS" in registered.summary
    warnings = {w.code: w.message for w in registered.warnings}
    assert warnings[WarningCode.INADEQUATE].startswith("the chain residuals are")
    assert f"line {BLUNDER_ROW + 2} (chain " in warnings[WarningCode.POSE_STANDS_OUT]
    assert not any("leg" in w.message for w in (*report.warnings, *registered.warnings))
