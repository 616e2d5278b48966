"""Later campaigns and inputs that do not fit say so: register's adequacy test, validate's
warnings (after worse than before, held-out chi-square, the line of a blunder), permuted
encoder columns named, a point blunder's line, a plan refused, residuals far below the
noise model. Analytic data with fixed seeds (tests/tracker_data.py)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.estimation.validation import fit_warnings, geometry_variances
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, write_point_csv
from calib.observations.poses import Measurements, write_csv
from calib.statistics.adequacy import adequacy_from_chi2
from calib.warning_records import WarningCode
from tests.tracker_data import campaign, perturbed, poses, radius, random_frames

NOISE = PoseNoise(sigma_position=10e-6, sigma_rotation=50e-6, sigma_encoder=0.0)
SIDECAR = {"noise": {"sigma_position": 10e-6, "sigma_rotation": 50e-6, "sigma_encoder": 0.0}}


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


def noisy(m: Measurements) -> Measurements:
    return Measurements(m.positions, m.quaternions, m.encoders, SIDECAR)


@pytest.fixture(scope="module")
def machine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A machine with scale errors measured in a tracker frame with 10 um noise (sidecar):
    a calibration campaign, identified, and a held-out campaign with the tracker moved."""
    d = tmp_path_factory.mktemp("machine")
    rng = np.random.default_rng(11)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    # Joint errors a few mm: the nominal misfits by far more than the noise.
    truth = truth.with_theta(truth.to_theta(48) + np.r_[rng.normal(0, 2e-3, 36), np.zeros(12)])
    first, second = random_frames(nominal, rng), random_frames(nominal, rng)
    write_design(nominal, d / "nominal.json")
    write_csv(noisy(campaign(truth, first, *poses(nominal, 50, rng), NOISE, rng)), d / "cal.csv")
    write_csv(noisy(campaign(truth, second, *poses(nominal, 30, rng), NOISE, rng)), d / "held.csv")
    code, _, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "r.json"), "--model", "48", "--frame", "tracker",
    )  # fmt: skip
    assert (code, err) == (0, ""), err
    return d


def _register(d: Path, geometry: str) -> tuple[int, str, str, dict[str, object]]:
    out = d / f"reg_{geometry}"
    code, stdout, err = run(
        "register", "--geometry", str(d / geometry), "--measurements", str(d / "held.csv"),
        "--out", str(out),
    )  # fmt: skip
    return code, stdout, err, json.loads(out.read_text())


def test_register_tests_the_fit_and_warns_when_the_geometry_does_not_fit(machine: Path) -> None:
    code, out, err, reg = _register(machine, "nominal.json")
    assert code == 0
    entry = reg["registration"]
    assert isinstance(entry, dict)
    fit = entry["adequacy"]
    assert fit["passed"] is False and fit["dof"] == 6 * 30 - 12
    assert "model adequacy" in out and "FAILED" in out
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: the leg residuals are ")
    assert "the geometry does not describe" in lines[0]
    assert entry["warnings"] and "x the noise model" in entry["warnings"][0]
    # The identified geometry fits the moved tracker's campaign: passed, silent.
    code, out, err, reg = _register(machine, "r.json")
    assert (code, err) == (0, "")
    entry = reg["registration"]
    assert isinstance(entry, dict)
    assert entry["adequacy"]["passed"] is True and entry["warnings"] == []
    # The geometry's share of the expected chi-square, from its std on these poses; the
    # re-registered result keeps the std, so used as a geometry it still allows for it.
    assert 1.0 < entry["geometry_allowance"] < 2.0
    given = geometry_variances(json.loads((machine / "r.json").read_text()))
    carried = geometry_variances(reg)
    assert given is not None and carried is not None
    assert np.array_equal(given[1], carried[1])
    assert geometry_variances(json.loads((machine / "nominal.json").read_text())) is None


def _validate(d: Path, geometry: Path, csv: Path) -> tuple[int, str, str, dict[str, object]]:
    out = d / "v.json"
    code, stdout, err = run(
        "validate", "--geometry", str(geometry), "--measurements", str(csv), "--frame",
        "tracker", "--nominal", str(d / "nominal.json"), "--out", str(out),
    )  # fmt: skip
    return code, stdout, err, json.loads(out.read_text())


def test_validate_is_silent_on_held_out_data_that_fit(machine: Path) -> None:
    code, out, err, report = _validate(machine, machine / "r.json", machine / "held.csv")
    assert (code, err) == (0, "")
    assert report["warnings"] == [] and report["adequacy"]["passed"] is True  # type: ignore[index]
    assert "held-out model adequacy" in out


def test_validate_names_the_line_of_a_blunder(machine: Path) -> None:
    rows = (machine / "held.csv").read_text().splitlines()
    cells = rows[7].split(",")  # line 8: data row 6
    cells[7] = repr(float(cells[7]) + 0.09)  # q1 off by 9 cm
    rows[7] = ",".join(cells)
    bad = machine / "blunder.csv"
    bad.write_text("\n".join(rows) + "\n")
    (machine / "blunder.meta.json").write_text(json.dumps(SIDECAR))
    code, _, err, report = _validate(machine, machine / "r.json", bad)
    assert code == 0
    lines = err.splitlines()
    assert any("held-out leg residuals are" in w and "x the noise model" in w for w in lines)
    named = [w for w in lines if "largest held-out residual" in w]
    assert len(named) == 1 and "line 8 (leg 1:" in named[0]
    assert report["adequacy"]["passed"] is False  # type: ignore[index]
    assert len(report["warnings"]) == len(lines)  # type: ignore[arg-type]


def test_validate_warns_when_after_is_worse_than_before(machine: Path) -> None:
    data = json.loads((machine / "r.json").read_text())
    data["leg_offsets"] = [1.2 * v for v in data["leg_offsets"]]
    wrong = machine / "wrong.json"
    wrong.write_text(json.dumps(data))
    code, _, err, _ = _validate(machine, wrong, machine / "held.csv")
    assert code == 0
    assert "worse than the nominal" in err and "does not describe this machine" in err
    assert "held-out leg residuals are" in err


def _base_frame_data(tmp_path: Path) -> tuple[Path, Measurements]:
    rng = np.random.default_rng(8)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    truth = truth.with_theta(truth.to_theta(36) + rng.normal(0, 2e-3, 36))
    m = campaign(truth, Frames.identity(), *poses(nominal, 40, rng))
    write_design(nominal, tmp_path / "nominal.json")
    return tmp_path / "nominal.json", m


@pytest.mark.parametrize("order", [[1, 2, 3, 4, 5, 0], [1, 0, 2, 3, 4, 5]])
def test_permuted_encoder_columns_are_named_in_one_line(tmp_path: Path, order: list[int]) -> None:
    nominal, m = _base_frame_data(tmp_path)
    write_csv(Measurements(m.positions, m.quaternions, m.encoders[:, order]), tmp_path / "m.csv")
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(tmp_path / "m.csv"),
        "--out", str(tmp_path / "r.json"),
    )  # fmt: skip
    assert code == 0
    lines = [w for w in err.splitlines() if "encoder columns look permuted" in w]
    assert len(lines) == 1
    said = ", ".join(f"q{k + 1} behaves as leg {j + 1}'s" for k, j in enumerate(order) if j != k)
    assert said in lines[0]


def test_in_order_columns_give_no_permutation_line(tmp_path: Path) -> None:
    nominal, m = _base_frame_data(tmp_path)
    write_csv(m, tmp_path / "m.csv")
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(tmp_path / "m.csv"),
        "--out", str(tmp_path / "r.json"),
    )  # fmt: skip
    assert code == 0 and "permuted" not in err


POINT_SIDECAR = {
    "point_noise": {"sigma_point": 10e-6, "distance_coefficient": 0.0, "sigma_encoder": 0.0}
}


def _point_files(tmp_path: Path, blunder: bool, joint_error: float = 0.0) -> None:
    """n.json (nominal and targets) and p.csv: 30 poses of 3 reflectors, 10 um noise, the
    tracker in its own frame; `blunder`: x1 of data row 11 (line 13) off by 5 cm."""
    rng = np.random.default_rng(3)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    truth = truth.with_theta(truth.to_theta(36) + rng.normal(0.0, joint_error, 36))
    c = rng.uniform(-0.8, 0.8, (3, 3)) * radius(nominal)
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    tb = Transform(np.array([1.5, -0.4, 0.8]), rotvec_to_matrix([0.3, -0.2, 1.1]))
    p, R = poses(nominal, 30, rng)
    q = inverse_kinematics(truth, p, R)
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    y = y + rng.normal(0.0, 10e-6, y.shape)
    if blunder:
        y[11, 0, 0] += 0.05
    write_point_csv(PointMeasurements(y, q, POINT_SIDECAR), tmp_path / "p.csv")
    doc = {**design_to_dict(nominal), "targets": c.tolist()}
    (tmp_path / "n.json").write_text(json.dumps(doc))


def test_point_register_and_validate_test_the_fit(tmp_path: Path) -> None:
    _point_files(tmp_path, blunder=False, joint_error=2e-3)
    code, out, err = run(
        "register", "--geometry", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "p.csv"), "--out", str(tmp_path / "reg.json"),
    )  # fmt: skip
    assert code == 0 and "FAILED" in out
    assert err.count("\n") == 1 and "point residuals are" in err
    entry = json.loads((tmp_path / "reg.json").read_text())["registration"]
    assert entry["adequacy"]["dof"] == 30 * 9 - 6 and entry["adequacy"]["passed"] is False
    code, _, err = run(
        "validate", "--geometry", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "p.csv"), "--frame", "tracker",
    )  # fmt: skip
    assert code == 0 and "held-out point residuals are" in err


def test_a_point_blunder_is_named_by_its_line(tmp_path: Path) -> None:
    _point_files(tmp_path, blunder=True)
    code, _, err = run(
        "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "p.csv"), "--out", str(tmp_path / "r.json"), "--frame", "tracker",
    )  # fmt: skip
    assert code == 0
    assert "larger than the noise model" in err
    assert "the largest pose residual is at line 13," in err


def test_a_plan_is_refused_and_exact_rows_with_stated_noise_warn(tmp_path: Path) -> None:
    nominal = default_design()
    write_design(nominal, tmp_path / "n.json")
    code, _, err = run(
        "plan", "--nominal", str(tmp_path / "n.json"), "--poses", "20", "--out",
        str(tmp_path / "plan.csv"),
    )  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "plan.meta.json").exists()
    code, _, err = run(
        "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "plan.csv"), "--out", str(tmp_path / "r.json"),
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "pose plan" in err and "bench run --plan" in err
    assert not (tmp_path / "r.json").exists()
    # The same rows without the sidecar, the noise given: far below the noise model.
    (tmp_path / "plan.meta.json").unlink()
    code, _, err = run(
        "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "plan.csv"), "--out", str(tmp_path / "r.json"),
        "--noise-pos", "1e-5", "--noise-rot", "5e-5", "--noise-enc", "0",
    )  # fmt: skip
    assert code == 0
    assert "x the noise model" in err and "the data are not measurements" in err


def test_rows_at_the_noise_level_do_not_warn_of_small_residuals(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    p, R = poses(nominal, 40, rng)
    m = noisy(campaign(truth, Frames.identity(), p, R, NOISE, rng))
    write_design(nominal, tmp_path / "n.json")
    write_csv(m, tmp_path / "m.csv")
    code, _, err = run(
        "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"),
    )  # fmt: skip
    assert (code, err) == (0, "")


def test_worse_than_before_within_the_noise_is_not_a_warning() -> None:
    passed = adequacy_from_chi2(100.0, 100)
    assert fit_warnings(10e-6, 12e-6, passed, None) == []
    failed = adequacy_from_chi2(1000.0, 100)
    lines = fit_warnings(10e-6, 12e-6, failed, None)
    assert [w.code for w in lines] == [WarningCode.WORSE_THAN_NOMINAL, WarningCode.INADEQUATE]
    assert "worse than the nominal" in lines[0].message
    # Without stated noise: only beyond the scatter the result's own std allows (a factor
    # 2, or 1.5 sqrt(allowance) when larger): an exact nominal and a result within its
    # std (0.022 mm after, 0.017 before) is not a wrong file.
    assert fit_warnings(17e-6, 22e-6, None, None) == []
    assert "worse than the nominal" in fit_warnings(10e-6, 21e-6, None, None)[0].message
    assert fit_warnings(10e-6, 29e-6, None, None, allowance=4.0) == []
    worse = fit_warnings(10e-6, 31e-6, None, None, allowance=4.0)
    assert worse[0].code is WarningCode.WORSE_THAN_NOMINAL


@pytest.fixture(scope="module")
def few(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A clean machine identified from 12 poses (10 um noise, sidecar, base frame) and
    150 held-out poses: the geometry's own error is then several times the noise."""
    d = tmp_path_factory.mktemp("few")
    rng = np.random.default_rng(1)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    write_design(nominal, d / "nominal.json")
    write_csv(noisy(campaign(truth, Frames.identity(), *poses(nominal, 12, rng), NOISE, rng)),
              d / "cal.csv")  # fmt: skip
    write_csv(noisy(campaign(truth, Frames.identity(), *poses(nominal, 150, rng), NOISE, rng)),
              d / "held.csv")  # fmt: skip
    code, _, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "r.json"), "--model", "36",
    )  # fmt: skip
    assert code == 0, err
    return d


def _validate_base(d: Path, geometry: str) -> tuple[str, str, dict[str, object]]:
    code, out, err = run(
        "validate", "--geometry", str(d / geometry), "--measurements", str(d / "held.csv"),
        "--nominal", str(d / "nominal.json"), "--out", str(d / "v.json"),
    )  # fmt: skip
    assert code == 0, err
    return out, err, json.loads((d / "v.json").read_text())


def test_a_geometry_from_few_poses_validates_clean_held_out_data(few: Path) -> None:
    # The old allowance 1 + 24 / 72 made these 150 clean poses fail (chi-square 5.7x its
    # dof, and a "blunder" line): the geometry's share, from its std on these poses, is
    # several times the noise.
    out, err, report = _validate_base(few, "r.json")
    assert err == "" and report["warnings"] == []
    assert report["adequacy"]["passed"] is True  # type: ignore[index]
    assert "held-out model adequacy" in out and "passed" in out
    # A wrong geometry (platform joint 1 moved 3 mm) still fails and says so.
    data = json.loads((few / "r.json").read_text())
    data["platform_joints"][0][0] += 3e-3
    (few / "wrong.json").write_text(json.dumps(data))
    _, err, report = _validate_base(few, "wrong.json")
    assert "held-out leg residuals are" in err and report["adequacy"]["passed"] is False  # type: ignore[index]


def test_register_with_assumed_noise_does_not_test(few: Path) -> None:
    plain = few / "plain.csv"
    plain.write_text((few / "held.csv").read_text())  # no sidecar: the noise is assumed
    code, out, err = run(
        "register", "--geometry", str(few / "nominal.json"), "--measurements", str(plain),
        "--out", str(few / "reg.json"),
    )  # fmt: skip
    assert code == 0 and "FAILED" not in out and "model adequacy not tested" in out
    assert "does not describe" not in err
    entry = json.loads((few / "reg.json").read_text())["registration"]
    assert "adequacy" not in entry and entry["warnings"] == []


def test_validate_and_register_warn_of_residuals_far_below_the_noise(few: Path) -> None:
    loud = few / "loud.csv"
    loud.write_text((few / "held.csv").read_text())
    (few / "loud.meta.json").write_text(
        json.dumps({"noise": {"sigma_position": 1e-3, "sigma_rotation": 5e-3, "sigma_encoder": 0}})
    )
    code, _, err = run(
        "validate", "--geometry", str(few / "r.json"), "--measurements", str(loud),
        "--out", str(few / "vl.json"),
    )  # fmt: skip
    assert code == 0 and "the noise figures are too large" in err
    assert any("too large" in w for w in json.loads((few / "vl.json").read_text())["warnings"])
    code, _, err = run(
        "register", "--geometry", str(few / "r.json"), "--measurements", str(loud),
        "--out", str(few / "rl.json"),
    )  # fmt: skip
    entry = json.loads((few / "rl.json").read_text())["registration"]
    assert code == 0 and "the noise figures are too large" in err
    assert any("too large" in w for w in entry["warnings"])


def test_point_validate_allows_for_the_result_and_its_targets(tmp_path: Path) -> None:
    _point_files(tmp_path, blunder=False)
    code, _, err = run(
        "identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
        str(tmp_path / "p.csv"), "--out", str(tmp_path / "r.json"), "--frame", "tracker",
    )  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert "target_std" in result
    code, _, err = run(
        "validate", "--geometry", str(tmp_path / "r.json"), "--measurements",
        str(tmp_path / "p.csv"), "--frame", "tracker", "--out", str(tmp_path / "v.json"),
    )  # fmt: skip
    report = json.loads((tmp_path / "v.json").read_text())
    assert (code, err) == (0, "") and report["adequacy"]["passed"] is True
    assert report["geometry_allowance"] > 1.0
    nominal = json.loads((tmp_path / "n.json").read_text())
    assert geometry_variances(nominal) is None
