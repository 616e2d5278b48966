"""A real hexapod (examples/jugglebot: 108 calibration poses, 60 held-out poses of another
day, motion capture): identify with the leg scales and the noise estimated, validate on
the held-out day with the frames re-registered. The README's figures are held here."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from calib.cli.main import main

DATA = Path(__file__).resolve().parents[2] / "examples" / "jugglebot"
# What the README states of the held-out day (a motion-capture floor of ~0.3 mm a leg).
AFTER_LEG_RMS = 0.40e-3  # [m]
IMPROVEMENT = 3.0


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def validated(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, object], str, Path]:
    d = tmp_path_factory.mktemp("jugglebot")
    result = d / "result.json"
    code, out, err = run(
        "identify", "--nominal", str(DATA / "nominal.json"), "--measurements",
        str(DATA / "calib.csv"), "--out", str(result), "--model", "48", "--frame", "tracker",
        "--noise", "estimate",
    )  # fmt: skip
    assert (code, err) == (0, ""), err
    assert "model adequacy: not tested" in out
    code, out, err = run(
        "validate", "--geometry", str(result), "--measurements", str(DATA / "valid.csv"),
        "--frame", "tracker", "--nominal", str(DATA / "nominal.json"), "--out",
        str(d / "validation.json"),
    )  # fmt: skip
    assert code == 0, err
    return json.loads((d / "validation.json").read_text()), err, result


def test_the_held_out_day_is_predicted_at_the_noise_floor(
    validated: tuple[dict[str, object], str, Path],
) -> None:
    report, _, _ = validated
    before, after = report["before"], report["after"]
    assert isinstance(before, dict) and isinstance(after, dict)
    assert after["leg_rms_all_m"] <= AFTER_LEG_RMS
    assert before["leg_rms_all_m"] >= IMPROVEMENT * after["leg_rms_all_m"]
    # Every leg better, not only the sum.
    assert all(a < b for a, b in zip(after["leg_rms_m"], before["leg_rms_m"], strict=True))


def test_the_held_out_day_is_tested_against_the_estimated_noise(
    validated: tuple[dict[str, object], str, Path],
) -> None:
    report, err, result = validated
    assert report["noise_origin"] == "result: estimated"
    assert err.startswith(f"note: noise from the result {result} (estimated")
    fit = report["adequacy"]
    assert isinstance(fit, dict) and fit["passed"] is True and report["warnings"] == []
    identified = json.loads(result.read_text())
    assert identified["adequacy"]["tested"] is False and identified["adequacy"]["passed"] is None
