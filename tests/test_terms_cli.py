"""`calib identify --terms`, `validate` and `register` with the non-geometric terms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.files.design_json import design_to_dict
from calib.mechanism.design import default_design
from calib.observations.poses import to_csv_text
from tests.cli_driver import NOISE, one_error_line, run
from tests.terms_data import SETTINGS, covariates, planted, term_campaign
from tests.tracker_data import perturbed, poses


def _campaign(folder: Path, name: str, n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    nominal = default_design()
    truth = perturbed(nominal, 48, np.random.default_rng(1))
    coeffs = planted(nominal, np.random.default_rng(2))
    m = term_campaign(truth, coeffs, *poses(nominal, n, rng), covariates(n, rng))
    (folder / f"{name}.csv").write_text(to_csv_text(m))
    (folder / f"{name}.meta.json").write_text(json.dumps(NOISE))
    nominal_json = {**design_to_dict(nominal), **SETTINGS.to_dict()}
    (folder / "n.json").write_text(json.dumps(nominal_json))
    return coeffs


def test_identify_with_terms_gives_them_back_and_validate_applies_them(tmp_path: Path) -> None:
    coeffs = _campaign(tmp_path, "m", 80, 3)
    _campaign(tmp_path, "h", 40, 4)
    base = ["calib", "identify", "--nominal", str(tmp_path / "n.json")]
    code, out, err = run(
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
    code, out, err = run(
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
