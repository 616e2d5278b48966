"""The noise an identification weights by, and `calib identify --method/--noise-*`."""

from __future__ import annotations

import io
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.cli.main import main
from calib.errors import CalibError, ConvergenceError
from calib.estimation.methods import ASSUMED_NOISE
from calib.estimation.procedure import identify_measurements, resolve_noise
from calib.estimation.result import IdentificationResult
from calib.files.design_json import write_design
from calib.mechanism.design import Design, Model, default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix, rotvec_to_matrix
from calib.observations.noise import PoseNoise, sample_measurements
from calib.observations.poses import Measurements, write_csv


def _measurements(metadata: Mapping[str, Any] | None = None) -> Measurements:
    rng = np.random.default_rng(5)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0, 1e-3, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.05, 0.05, (40, 3))
    R = rotvec_to_matrix(rng.uniform(-0.15, 0.15, (40, 3))) @ R0
    return Measurements(p, matrix_to_quat(R), inverse_kinematics(truth, p, R), metadata or {})


def test_noise_comes_from_options_then_metadata_then_an_assumption() -> None:
    m = _measurements(PoseNoise(2e-6, 7e-6).to_metadata())
    from_meta = resolve_noise(m, "m.meta.json")
    assert from_meta.noise == PoseNoise(2e-6, 7e-6, 0.0)
    assert from_meta.origin.startswith("noise from metadata")
    mixed = resolve_noise(m, "m.meta.json", sigma_encoder=1e-7)
    assert mixed.noise == PoseNoise(2e-6, 7e-6, 1e-7)
    assert "options and metadata" in mixed.origin
    assumed = resolve_noise(_measurements(), "m.meta.json")
    assert assumed.noise == ASSUMED_NOISE and "noise not given, assumed" in assumed.origin
    given = resolve_noise(_measurements(), "m.meta.json", 1e-6, 1e-6, 0.0)
    assert given.noise == PoseNoise(1e-6, 1e-6, 0.0) and "from options" in given.origin


def test_noise_free_metadata_is_weighted_by_the_assumption_and_says_so() -> None:
    m = _measurements(PoseNoise(0.0, 0.0).to_metadata())
    choice = resolve_noise(m, "m.meta.json")
    assert choice.noise == ASSUMED_NOISE
    assert "cannot weight residuals" in choice.origin
    with pytest.raises(CalibError, match=r"noise options: .* cannot weight residuals"):
        resolve_noise(_measurements(), "m.meta.json", 0.0, 0.0, 0.0)


def test_cli_default_is_gls_and_states_the_assumed_noise(tmp_path: Path) -> None:
    write_design(default_design(), tmp_path / "n.json")
    write_csv(_measurements(), tmp_path / "m.csv")
    out, err = io.StringIO(), io.StringIO()
    argv = ["identify", "--nominal", str(tmp_path / "n.json")]
    argv += ["--measurements", str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json")]
    assert main(argv, out, err) == 0, err.getvalue()
    assert "noise not given, assumed" in out.getvalue()
    result = json.loads((tmp_path / "r.json").read_text())
    assert result["method"] == "gls"
    assert any("assumed" in note for note in result["notes"])


def test_cli_weights_by_the_noise_given_and_reports_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    clean = _measurements()
    noise = PoseNoise(5e-6, 25e-6, 0.0)
    noisy = sample_measurements(
        clean.positions, quat_to_matrix(clean.quaternions), clean.encoders, noise, rng
    )
    write_design(default_design(), tmp_path / "n.json")
    write_csv(Measurements(noisy.positions, noisy.quaternions, noisy.encoders), tmp_path / "m.csv")
    argv = ["identify", "--nominal", str(tmp_path / "n.json")]
    argv += ["--measurements", str(tmp_path / "m.csv")]
    stds = {}
    for scale in (1.0, 2.0):
        out = tmp_path / f"r{scale}.json"
        extra = ["--noise-pos", str(5e-6 * scale), "--noise-rot", str(25e-6 * scale)]
        assert main([*argv, "--out", str(out), *extra], io.StringIO(), io.StringIO()) == 0
        stds[scale] = np.array(json.loads(out.read_text())["parameter_std"])
    # The GLS covariance is the inverse Fisher information: it scales with sigma^2,
    # so the reported std doubles exactly (up to the estimate, which is scale-invariant).
    np.testing.assert_allclose(stds[2.0], 2.0 * stds[1.0], rtol=1e-9)


@pytest.mark.parametrize("option", ["--noise-pos", "--noise-rot", "--noise-enc"])
def test_cli_rejects_a_negative_noise_in_one_line(tmp_path: Path, option: str) -> None:
    write_design(default_design(), tmp_path / "n.json")
    write_csv(_measurements(), tmp_path / "m.csv")
    err = io.StringIO()
    argv = ["identify", "--nominal", str(tmp_path / "n.json"), "--measurements"]
    argv += [str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), f"{option}=-1e-6"]
    assert main(argv, io.StringIO(), err) == 2
    assert err.getvalue().count("\n") == 1 and "must be a finite number >= 0" in err.getvalue()
    assert not (tmp_path / "r.json").exists()


def _translation_only_with_tracker_jitter() -> Measurements:
    """Poses that differ by translation only, measured by a 10 um / 50 urad tracker."""
    rng = np.random.default_rng(8)
    nominal = default_design()
    truth = nominal.with_theta(nominal.to_theta(36) + rng.normal(0, 1e-3, 36))
    p0, R0 = home_pose(nominal)
    p = p0 + rng.uniform(-0.05, 0.05, (60, 3))
    R = np.broadcast_to(R0, (60, 3, 3))
    clean = inverse_kinematics(truth, p, R)
    noise = PoseNoise(10e-6, 50e-6, 0.0)
    return sample_measurements(p, R, clean, noise, rng)


@pytest.mark.parametrize("method", ["paper", "gls", "gls-robust"])
def test_poses_that_cannot_determine_the_parameters_are_refused(
    tmp_path: Path, method: str
) -> None:
    write_design(default_design(), tmp_path / "n.json")
    write_csv(_translation_only_with_tracker_jitter(), tmp_path / "m.csv")
    err = io.StringIO()
    argv = ["identify", "--nominal", str(tmp_path / "n.json"), "--measurements"]
    argv += [str(tmp_path / "m.csv"), "--out", str(tmp_path / "r.json"), "--method", method]
    assert main(argv, io.StringIO(), err) == 2
    message = err.getvalue()
    assert message.count("\n") == 1 and "not determined at this noise" in message
    # The rotations only jitter by 50 urad, so a_i and b_i move together: the weakest
    # direction leads with one joint coordinate and the same coordinate of its partner.
    lead = re.search(
        r"the weakest, -?([ab])(\d)([xyz]) [+-] (?:[\d.]+\*)?([ab])(\d)([xyz])", message
    )
    assert lead is not None and lead[1] != lead[4] and lead.group(2, 3) == lead.group(5, 6)
    assert not (tmp_path / "r.json").exists()


def test_an_identification_that_does_not_converge_is_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import calib.estimation.methods
    from calib.estimation.paper import SolverOptions, identify_paper

    def one_step(
        nominal: Design, m: Measurements, model: Model, noise: PoseNoise | None, frame: str
    ) -> IdentificationResult:
        return identify_paper(nominal, m, model, SolverOptions(max_iter=1))

    monkeypatch.setitem(calib.estimation.methods.METHODS, "paper", one_step)
    m = _measurements()
    with pytest.raises(ConvergenceError, match="did not converge in 1 iterations"):
        identify_measurements(default_design(), m, 36, "paper", resolve_noise(m, "meta"))


def test_point_noise_follows_the_same_rules_as_pose_noise() -> None:
    from calib.estimation.point_procedure import ASSUMED_POINT_NOISE, resolve_point_noise
    from calib.mechanism.frames import Transform
    from calib.observations.points import PointMeasurements, PointNoise
    from tests.point_data import measure, targets_for
    from tests.tracker_data import poses

    rng = np.random.default_rng(31)
    nominal = default_design()
    c = targets_for(nominal, 2, rng)
    m = measure(nominal, c, Transform.identity(), *poses(nominal, 20, rng))
    recorded = PointMeasurements(m.points, m.encoders, PointNoise(2e-6, 0.0, 1e-7).to_metadata())
    exact = PointMeasurements(m.points, m.encoders, PointNoise(0.0).to_metadata())
    # An encoder sigma alone leaves the tracker's level assumed, as for poses.
    partly = resolve_point_noise(m, "s", sigma_encoder=1e-6)
    assert partly.assumed and partly.kind == "assumed" and "partly given" in partly.origin
    assert partly.noise == PointNoise(ASSUMED_POINT_NOISE.sigma_point, 0.0, 1e-6)
    given = resolve_point_noise(m, "s", sigma_point=3e-6)
    assert not given.assumed and given.kind == "given"
    assert given.origin.startswith("noise from options and assumed")
    both = resolve_point_noise(m, "s", 3e-6, None, 1e-6)
    assert both.kind == "given" and both.origin.startswith("noise from options:")
    mixed = resolve_point_noise(recorded, "s", sigma_encoder=2e-7)
    assert mixed.noise == PointNoise(2e-6, 0.0, 2e-7) and "options and metadata" in mixed.origin
    assert resolve_point_noise(recorded, "s").kind == "sidecar"
    free = resolve_point_noise(exact, "s")
    assert free.noise == ASSUMED_POINT_NOISE and "cannot weight residuals" in free.origin
    # An option is never dropped: one that leaves the points unweighted is refused.
    with pytest.raises(CalibError, match=r"noise options: .* cannot weight residuals"):
        resolve_point_noise(exact, "s", sigma_encoder=1e-6)
    with pytest.raises(CalibError, match="do not also give --noise-enc, --noise-pos"):
        resolve_point_noise(m, "s", 1e-6, None, 1e-6, estimate=True)
    with pytest.raises(CalibError, match="--noise-rot does not apply to point measurements"):
        resolve_point_noise(m, "s", sigma_rotation=1e-5)
