"""Which noise weighs a campaign, said in the JSON ("noise_origin") and, when validate or
register take it from the result, on stderr: a result whose noise was estimated reports
its adequacy as not tested, and a later campaign given no noise is tested against the
result's noise (which these residuals did not make). Analytic data, fixed seeds."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.estimation.noise_source import choice_kind
from calib.estimation.procedure import resolve_noise
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements, write_csv
from tests.tracker_data import campaign, perturbed, poses, random_frames

NOISE = PoseNoise(sigma_position=20e-6, sigma_rotation=100e-6, sigma_encoder=5e-6)


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def machine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Calibration and held-out campaigns (no sidecars) of one machine in a tracker frame;
    a third held-out campaign five times noisier; the calibration identified with its
    noise estimated."""
    d = tmp_path_factory.mktemp("noise_source")
    rng = np.random.default_rng(23)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    first, second = random_frames(nominal, rng), random_frames(nominal, rng)
    write_design(nominal, d / "nominal.json")
    for name, frames, n, noise in (("cal", first, 60, NOISE), ("held", second, 30, NOISE),
                                   ("loud", second, 30, NOISE.scaled(5.0))):  # fmt: skip
        m = campaign(truth, frames, *poses(nominal, n, rng), noise, rng)
        # As a real machine's files: no sidecar says the noise.
        write_csv(Measurements(m.positions, m.quaternions, m.encoders), d / f"{name}.csv")
    code, out, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "r.json"), "--model", "48", "--frame", "tracker", "--noise", "estimate",
    )  # fmt: skip
    assert code == 0, err
    assert "model adequacy: not tested" in out
    return d


def _validate(d: Path, held: str, *extra: str) -> tuple[str, str, dict[str, object]]:
    code, out, err = run(
        "validate", "--geometry", str(d / "r.json"), "--measurements", str(d / held),
        "--frame", "tracker", "--out", str(d / "v.json"), *extra,
    )  # fmt: skip
    assert code == 0, err
    return out, err, json.loads((d / "v.json").read_text())


def test_an_estimated_noise_reports_its_adequacy_as_not_tested(machine: Path) -> None:
    result = json.loads((machine / "r.json").read_text())
    assert result["noise_origin"] == "estimated"
    fit = result["adequacy"]
    assert fit["passed"] is None and fit["tested"] is False
    # The figures stay, and say why nothing was tested: chi-square / dof is 1.
    assert fit["variance_factor"] == pytest.approx(1.0, rel=1e-6)
    sigmas = result["noise"]
    assert sigmas["sigma_position"] == pytest.approx(NOISE.sigma_position, rel=0.3)


def test_validate_and_register_use_the_results_noise_and_say_so(machine: Path) -> None:
    out, err, report = _validate(machine, "held.csv")
    assert report["noise_origin"] == "result: estimated"
    result = json.loads((machine / "r.json").read_text())
    assert report["noise"] == result["noise"]
    assert err.startswith(f"note: noise from the result {machine / 'r.json'} (estimated")
    assert "not tested" not in out
    fit = report["adequacy"]
    assert isinstance(fit, dict) and fit["passed"] is True
    code, out, err = run(
        "register", "--geometry", str(machine / "r.json"), "--measurements",
        str(machine / "held.csv"), "--out", str(machine / "r2.json"),
    )  # fmt: skip
    assert code == 0 and err.startswith("note: noise from the result")
    entry = json.loads((machine / "r2.json").read_text())["registration"]
    assert entry["noise_origin"] == "result: estimated" and entry["adequacy"]["passed"] is True
    # The re-registered result describes another campaign: no calibration noise carried over.
    assert "noise_origin" not in json.loads((machine / "r2.json").read_text())


def test_the_held_out_test_against_the_results_noise_can_fail(machine: Path) -> None:
    _, err, report = _validate(machine, "loud.csv")
    fit = report["adequacy"]
    assert isinstance(fit, dict) and fit["passed"] is False
    assert fit["residual_factor"] > 3.0
    assert "held-out leg residuals are" in err


def test_options_and_a_sidecar_come_before_the_results_noise(machine: Path) -> None:
    _, err, report = _validate(machine, "held.csv", "--noise-pos", "2e-5", "--noise-rot",
                                 "1e-4", "--noise-enc", "5e-6")  # fmt: skip
    assert report["noise_origin"] == "given" and err == ""
    held = machine / "held.csv"
    side = Measurements(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.zeros((1, 6)))
    side = Measurements(side.positions, side.quaternions, side.encoders, NOISE.to_metadata())
    write_csv(side, machine / "one.csv")  # only for its sidecar
    (machine / "side.csv").write_text(held.read_text())
    (machine / "side.meta.json").write_text((machine / "one.meta.json").read_text())
    _, err, report = _validate(machine, "side.csv")
    assert report["noise_origin"] == "sidecar" and err == ""


def test_a_result_with_assumed_noise_is_not_a_noise_source(machine: Path) -> None:
    result = json.loads((machine / "r.json").read_text())
    result["noise_origin"] = "assumed"
    (machine / "r.json").write_text(json.dumps(result))
    try:
        out, err, report = _validate(machine, "held.csv")
    finally:
        result["noise_origin"] = "estimated"
        (machine / "r.json").write_text(json.dumps(result))
    assert report["noise_origin"] == "assumed" and "adequacy" not in report
    assert "held-out model adequacy not tested: noise not given" in out and err == ""


def test_every_resolved_choice_has_its_word() -> None:
    m = Measurements(np.array([[0.0, 0, 0.5], [0.01, 0, 0.5]]), np.tile([1.0, 0, 0, 0], (2, 1)),
                     np.array([[0.0] * 6, [0.01] * 6]))  # fmt: skip
    recorded = Measurements(m.positions, m.quaternions, m.encoders, NOISE.to_metadata())
    exact = Measurements(m.positions, m.quaternions, m.encoders,
                         PoseNoise(0.0, 0.0, 0.0).to_metadata())  # fmt: skip
    cases = [
        (resolve_noise(m, "s"), "assumed"),
        (resolve_noise(m, "s", 1e-5), "assumed"),  # partly given: the level is a guess
        (resolve_noise(m, "s", 1e-5, 5e-5), "given"),
        (resolve_noise(recorded, "s"), "sidecar"),
        (resolve_noise(recorded, "s", 1e-5), "given"),
        (resolve_noise(exact, "s"), "assumed"),  # noise-free recording: assumed instead
        (resolve_noise(m, "s", estimate=True), "estimated"),
    ]
    assert [choice_kind(c) for c, _ in cases] == [k for _, k in cases]


def test_a_point_result_states_its_noise_and_validate_uses_it(tmp_path: Path) -> None:
    from calib.files.design_json import design_to_dict
    from calib.mechanism.frames import Transform
    from calib.mechanism.ik import inverse_kinematics
    from calib.mechanism.rotations import rotvec_to_matrix
    from calib.observations.points import PointMeasurements, write_point_csv
    from tests.tracker_data import radius

    rng = np.random.default_rng(9)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    c = rng.uniform(-0.8, 0.8, (2, 3)) * radius(nominal)
    tb = Transform(np.array([1.5, -0.4, 0.8]), rotvec_to_matrix([0.3, -0.2, 1.1]))
    sidecar = {"point_noise": {"sigma_point": 10e-6, "distance_coefficient": 0.0,
                               "sigma_encoder": 0.0}}  # fmt: skip
    for name, n, meta in (("cal", 30, sidecar), ("held", 12, {})):
        p, R = poses(nominal, n, rng)
        y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
        y = y + rng.normal(0.0, 10e-6, y.shape)
        q = inverse_kinematics(truth, p, R)
        write_point_csv(PointMeasurements(y, q, meta), tmp_path / f"{name}.csv")
    (tmp_path / "n.json").write_text(json.dumps({**design_to_dict(nominal), "targets": c.tolist()}))
    code, _, err = run("identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
                       str(tmp_path / "cal.csv"), "--out", str(tmp_path / "r.json"),
                       "--frame", "tracker")  # fmt: skip
    assert code == 0, err
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["noise_origin"] == "sidecar" and result["point_noise"] == sidecar["point_noise"]
    code, _, err = run("validate", "--geometry", str(tmp_path / "r.json"), "--measurements",
                       str(tmp_path / "held.csv"), "--frame", "tracker", "--out",
                       str(tmp_path / "v.json"))  # fmt: skip
    assert code == 0 and err.startswith("note: noise from the result")
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["noise_origin"] == "result: sidecar" and report["adequacy"]["passed"] is True
