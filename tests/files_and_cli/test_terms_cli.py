"""`calib identify --terms`, `validate` and `register` with the non-geometric terms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.estimation.gauge import design_in_gauge, gauge_transforms
from calib.files.design_json import design_to_dict
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.rotations import rotvec_to_matrix
from calib.mechanism.terms import Covariates
from calib.observations.poses import to_csv_text
from tests.cli_driver import NOISE, one_error_line, run
from tests.terms_data import SETTINGS, covariates, planted, term_campaign
from tests.tracker_data import perturbed, poses


def _campaign(
    folder: Path, name: str, n: int, seed: int, frames: Frames | None = None
) -> dict[str, np.ndarray]:
    """`name`.csv (noise-free, planted terms, its sidecar) and n.json with the load."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    truth = perturbed(nominal, 48, np.random.default_rng(1))
    if frames is not None:
        truth = design_in_gauge(truth, *gauge_transforms(truth, nominal))
    coeffs = planted(nominal, np.random.default_rng(2))
    m = term_campaign(truth, coeffs, *poses(nominal, n, rng), covariates(n, rng), frames)
    (folder / f"{name}.csv").write_text(to_csv_text(m))
    (folder / f"{name}.meta.json").write_text(json.dumps(NOISE))
    nominal_json = {**design_to_dict(nominal), **SETTINGS.to_dict()}
    (folder / "n.json").write_text(json.dumps(nominal_json))
    return coeffs


def test_identify_with_terms_gives_them_back_and_validate_applies_them(tmp_path: Path) -> None:
    coeffs = _campaign(tmp_path, "m", 80, 3)
    _campaign(tmp_path, "h", 40, 4)
    base = ["calib", "identify", "--nominal", str(tmp_path / "n.json")]
    code, _out, err = run(
        [*base, "--measurements", str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"),
         "--model", "48", "--terms", "thermal,backlash,compliance"]
    )  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["terms"] == ["thermal", "backlash", "compliance"]
    assert result["model"] == 48 and len(result["parameter_std"]) == 48 + 18
    for term, key in (("thermal", "leg_thermal"), ("backlash", "leg_backlash")):
        np.testing.assert_allclose(result[key], coeffs[term], rtol=1e-8)
    np.testing.assert_allclose(result["leg_compliance"], coeffs["compliance"], rtol=1e-7)
    code, _out, err = run(
        ["calib", "validate", "--geometry", str(tmp_path / "r.json"),
         "--measurements", str(tmp_path / "h.csv"), "--out", str(tmp_path / "v.json")]
    )  # fmt: skip
    assert code == 0, err
    after = json.loads((tmp_path / "v.json").read_text())["after"]
    # Noise-free: the held-out legs fit to round-off of the leg lengths.
    assert after["leg_rms_all_m"] <= 1e-12, after
    # The same geometry without its terms leaves their micrometres in the residuals.
    plain = {k: v for k, v in result.items() if k not in ("terms", "leg_thermal",
             "leg_backlash", "leg_compliance")}  # fmt: skip
    plain["parameter_std"] = result["parameter_std"][:48]
    (tmp_path / "p.json").write_text(json.dumps(plain))
    code, _out, err = run(
        ["calib", "validate", "--geometry", str(tmp_path / "p.json"),
         "--measurements", str(tmp_path / "h.csv"), "--out", str(tmp_path / "w.json")]
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((tmp_path / "w.json").read_text())["after"]["leg_rms_all_m"] > 1e-6


@pytest.mark.parametrize(
    ("column", "term", "needle"),
    [("temp", "thermal", "column temp"), ("dir1", "backlash", "dir1..dir6")],
)
def test_a_missing_covariate_is_one_error_line(
    tmp_path: Path, column: str, term: str, needle: str
) -> None:
    _campaign(tmp_path, "m", 30, 5)
    lines = (tmp_path / "m.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [k for k, c in enumerate(header) if not c.startswith(column[:3])]
    text = "\n".join(",".join(row.split(",")[k] for k in keep) for row in lines) + "\n"
    (tmp_path / "m.csv").write_text(text)
    code, out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--terms", term]
    )  # fmt: skip
    one_error_line(code, out, err, "m.csv", needle)
    assert not (tmp_path / "r.json").exists()


def test_tracker_frame_identify_and_register_with_terms(tmp_path: Path) -> None:
    frames = Transform(
        np.array([2.0, -1.0, 0.5]), rotvec_to_matrix(np.array([[0.3, -0.2, 1.0]]))[0]
    )
    marker = Transform(
        np.array([0.01, 0.02, 0.03]), rotvec_to_matrix(np.array([[0.1, 0.2, 0.0]]))[0]
    )
    coeffs = _campaign(tmp_path, "m", 80, 6, Frames(frames, marker))
    _campaign(tmp_path, "h", 40, 7, Frames(frames, marker))
    code, _out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--model", "48",
         "--frame", "tracker", "--terms", "thermal,backlash,compliance"]
    )  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    np.testing.assert_allclose(result["leg_backlash"], coeffs["backlash"], rtol=1e-7)
    np.testing.assert_allclose(result["base_in_tracker"]["position"], frames.position, atol=1e-9)
    code, _out, err = run(
        ["calib", "register", "--geometry", str(tmp_path / "r.json"), "--measurements",
         str(tmp_path / "h.csv"), "--out", str(tmp_path / "g.json")]
    )  # fmt: skip
    assert code == 0, err
    again = json.loads((tmp_path / "g.json").read_text())
    # The terms applied, the later campaign fits the geometry up to the second-order error
    # of the leg forces taken at the closed-form frames (c f ~ 1 um times their ~1e-5 rad
    # error, calib.estimation.terms_apply): measured 6e-11 m.
    assert again["registration"]["residual_rms"] <= 1e-9, again["registration"]
    np.testing.assert_allclose(again["base_in_tracker"]["position"], frames.position, atol=1e-9)


def test_the_api_takes_terms_and_a_file_without_them_is_unchanged(tmp_path: Path) -> None:
    import calib

    _campaign(tmp_path, "m", 60, 8)
    nominal = calib.read_design(tmp_path / "n.json")
    data = calib.read_measurements(tmp_path / "m.csv")
    found = calib.identify(nominal, data, model=48, terms=["compliance", "thermal"])
    assert found.content["terms"] == ["thermal", "compliance"]
    assert len(found.content["parameter_std"]) == 48 + 12
    assert "leg_backlash" not in found.content
    # Without terms the identification ignores the covariate columns: the same estimate,
    # bit for bit, as the file stripped of them; the detection reads them (the planted
    # terms are named from the recorded columns).
    plain = calib.identify(nominal, data, model=48)
    assert "terms" not in plain.content
    lines = (tmp_path / "m.csv").read_text().splitlines()
    text = "\n".join(",".join(row.split(",")[:13]) for row in lines) + "\n"
    (tmp_path / "s.csv").write_text(text)
    (tmp_path / "s.meta.json").write_text(json.dumps(NOISE))
    stripped = calib.identify(nominal, calib.read_measurements(tmp_path / "s.csv"), model=48)
    for key in ("base_joints", "platform_joints", "leg_offsets", "leg_scales", "parameter_std"):
        assert plain.content[key] == stripped.content[key], key
    named = " ".join(plain.content["warnings"])
    assert "(dir1..dir6)" in named and "try --terms backlash" in named


@pytest.mark.parametrize(
    ("extra", "edit", "needles"),
    [
        (["--terms", "heat"], None, ["unknown term(s) heat"]),
        (
            ["--terms", "thermal", "--method", "paper", "--frame", "tracker"],
            None,
            ["the paper's method takes --terms in the base frame only"],
        ),
        (["--terms", "thermal"], "load", ["n.json", "load.mass"]),
        (["--terms", "backlash"], "dir", ["m.csv", "line 3, column dir2", "+1 (outward)"]),
    ],
)
def test_bad_term_inputs_are_one_error_line(
    tmp_path: Path, extra: list[str], edit: str | None, needles: list[str]
) -> None:
    _campaign(tmp_path, "m", 30, 9)
    if edit == "load":
        doc = json.loads((tmp_path / "n.json").read_text())
        doc["load"]["mass"] = "heavy"
        (tmp_path / "n.json").write_text(json.dumps(doc))
    if edit == "dir":
        lines = (tmp_path / "m.csv").read_text().splitlines()
        k = lines[0].split(",").index("dir2")
        cells = lines[2].split(",")
        cells[k] = "0.0"
        lines[2] = ",".join(cells)
        (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    code, out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), *extra]
    )  # fmt: skip
    one_error_line(code, out, err, *needles)
    assert not (tmp_path / "r.json").exists()


def test_validate_at_another_fixed_temperature_applies_the_thermal_term(tmp_path: Path) -> None:
    """Calibrated through a warm-up, validated at 26 deg C throughout: the thermal growth
    the model predicts there is applied (held-out legs fit to round-off)."""
    _campaign(tmp_path, "m", 60, 10)
    rng = np.random.default_rng(11)
    nominal = default_design()
    truth = perturbed(nominal, 48, np.random.default_rng(1))
    coeffs = planted(nominal, np.random.default_rng(2))
    cov = covariates(30, rng)
    warm = Covariates(np.full((30, 6), 26.0), cov.direction, cov.mass)
    held = term_campaign(truth, coeffs, *poses(nominal, 30, rng), warm)
    (tmp_path / "h.csv").write_text(to_csv_text(held))
    (tmp_path / "h.meta.json").write_text(json.dumps(NOISE))
    code, _out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--model", "48",
         "--terms", "thermal,backlash,compliance"]
    )  # fmt: skip
    assert code == 0, err
    code, _out, err = run(
        ["calib", "validate", "--geometry", str(tmp_path / "r.json"),
         "--measurements", str(tmp_path / "h.csv"), "--out", str(tmp_path / "v.json")]
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((tmp_path / "v.json").read_text())["after"]["leg_rms_all_m"] <= 1e-12


def test_a_term_left_out_of_terms_is_named(tmp_path: Path) -> None:
    _campaign(tmp_path, "m", 60, 12)
    code, _out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--model", "48",
         "--terms", "thermal,compliance"]
    )  # fmt: skip
    assert code == 0, err
    assert "try --terms backlash" in err
    assert "try --terms thermal" not in err and "try --terms compliance" not in err


def test_the_papers_method_takes_terms_in_the_base_frame(tmp_path: Path) -> None:
    coeffs = _campaign(tmp_path, "m", 60, 13)
    code, _out, err = run(
        ["calib", "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
         str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--model", "48",
         "--method", "paper", "--terms", "thermal,backlash,compliance"]
    )  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["method"] == "paper" and "adequacy" in result
    np.testing.assert_allclose(result["leg_thermal"], coeffs["thermal"], rtol=1e-8)
