"""Identification from reflector positions (calib.estimation.point_*): Jacobians, noise-free
recovery, the bound in Monte Carlo, the minimum pose count, the command line."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.cli.main import main
from calib.errors import IdentifiabilityError
from calib.estimation.gauge import frames_in_gauge, poses_in_gauge, to_gauge
from calib.estimation.noise_source import NoiseChoice
from calib.estimation.point_forward import point_linearise
from calib.estimation.point_problem import (
    PointEstimate,
    minimum_point_poses,
    update_point_estimate,
)
from calib.estimation.point_procedure import (
    identify_point_measurements,
    identify_points,
    point_observations,
)
from calib.estimation.robust import standing_out_warning
from calib.files.design_json import design_to_dict
from calib.mechanism.design import Design, Model, default_design
from calib.mechanism.frames import Transform
from calib.observations.points import (
    PointMeasurements,
    PointNoise,
    read_point_csv,
    write_point_csv,
)
from calib.statistics.fisher import point_cramer_rao_bound
from calib.warning_records import WarningCode
from tests.designs import DESIGNS
from tests.point_data import measure, targets_for
from tests.tracker_data import perturbed, poses, radius, random_frames

Array = NDArray[np.float64]
NOISE = PointNoise(10e-6, 0.0, 1e-6)


@pytest.mark.parametrize("tracker", [False, True])
def test_point_jacobian_matches_central_differences(tracker: bool) -> None:
    rng = np.random.default_rng(5)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    c = targets_for(nominal, 2, rng)
    tb = random_frames(nominal, rng).base_in_tracker
    m = measure(truth, c, tb, *poses(nominal, 6, rng))
    est = PointEstimate(perturbed(nominal, 48, rng), tb if tracker else None, c + 1e-3)
    lin = point_linearise(est.design, est.targets, est.base_in_tracker, m, 48, NOISE)
    h = 1e-6
    P = lin.jacobian.shape[-1]
    fd = np.empty_like(lin.jacobian)
    for k in range(P):
        e = np.zeros(P)
        e[k] = h
        r = [
            point_linearise(x.design, x.targets, x.base_in_tracker, m, 48, NOISE).residuals
            for x in (update_point_estimate(est, 48, e), update_point_estimate(est, 48, -e))
        ]
        fd[..., k] = (r[0] - r[1]) / (2 * h)
    # Central differences: h^2 |y'''| / 6 ~ 1e-12 plus the forward kinematics' own
    # tolerance (1e-13 m) over h: ~1e-7 at worst; a wrong sign or lever arm is O(1).
    np.testing.assert_allclose(lin.jacobian, fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("model", [36, 48])
@pytest.mark.parametrize("name", ["default", "micro", "large"])
def test_noise_free_recovery_from_points(name: str, model: Model, k: int) -> None:
    nominal = DESIGNS[name]
    rng = np.random.default_rng(500 + model + k)
    truth = perturbed(nominal, model, rng)
    frames = random_frames(nominal, rng, upside_down=k == 3)
    c = targets_for(nominal, k, rng)
    c_nominal = c + rng.normal(0.0, 0.02 * radius(nominal), c.shape)  # drawn 2 % off
    m = measure(truth, c, frames.base_in_tracker, *poses(nominal, 100, rng))
    result = identify_points(nominal, c_nominal, m, model, NOISE, "tracker")
    assert result.status == "converged" and result.frames is not None
    assert result.targets is not None
    truth_g, G, H = to_gauge(truth, nominal)
    tb = frames_in_gauge(frames, G, H).base_in_tracker
    # Round-off floor as in tests/estimation/test_tracker_frame.py; measured <= 6e-13.
    assert np.abs(result.theta - truth_g.to_theta(model)).max() <= 1e-12
    assert np.abs(result.targets - H.apply(c)).max() <= 1e-12
    got = result.frames.base_in_tracker
    assert np.abs(got.position - tb.position).max() <= 1e-12
    assert np.abs(got.rotation - tb.rotation).max() <= 1e-12


def test_no_pose_stands_out_of_noise_free_points_and_a_blunder_does() -> None:
    nominal = default_design()
    rng = np.random.default_rng(505)
    frames = random_frames(nominal, rng)
    c = targets_for(nominal, 1, rng)
    m = measure(nominal, c, frames.base_in_tracker, *poses(nominal, 20, rng))
    obs = point_observations(nominal, c, m, 36, NOISE, "tracker")
    result = identify_points(nominal, c, m, 36, NOISE, "tracker")
    assert result.targets is not None and result.frames is not None
    at = PointEstimate(result.design, result.frames.base_in_tracker, result.targets)
    assert standing_out_warning(obs, at) is None  # noise-free: nothing stands out
    points = m.points.copy()
    points[7, 0, 2] += 2e-3  # a 2 mm blunder on line 9 (header, then 0-based row 7)
    blunder = dataclasses.replace(obs, measurements=dataclasses.replace(m, points=points))
    line = standing_out_warning(blunder, at)
    assert line is not None and "line 9" in line


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 3])
def test_point_gls_attains_the_gauge_fixed_bound(k: int) -> None:
    rng = np.random.default_rng(60 + k)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    frames = random_frames(nominal, rng)
    c = targets_for(nominal, k, rng)
    p, R = poses(nominal, 60, rng)
    truth_g, G, H = to_gauge(truth, nominal)
    tb = frames_in_gauge(frames, G, H).base_in_tracker
    bound = point_cramer_rao_bound(
        truth_g, H.apply(c), *poses_in_gauge(p, R, G, H), NOISE, 36, tb, nominal
    )
    pinv = np.linalg.pinv(bound, rcond=1e-10, hermitian=True)
    trials = 100
    maha, z2 = [], []
    for _ in range(trials):
        m = measure(truth, c, frames.base_in_tracker, p, R, NOISE, rng)
        result = identify_points(nominal, c, m, 36, NOISE, "tracker")
        e = result.theta - truth_g.to_theta(36)
        maha.append(float(e @ pinv @ e))
        z2.append(float(np.mean((e / result.parameter_std) ** 2)))
    # e^T B^+ e ~ chi-square(24) (36 less the 12 gauge directions): the mean of 100 has
    # sd sqrt(48 / 100) = 0.69; 4 sd = 2.8.
    assert abs(np.mean(maha) - 24.0) <= 2.8
    # Mean z^2 over correlated parameters: per-trial variance <= 2, 4 sd of the mean 0.57.
    assert abs(np.mean(z2) - 1.0) <= 0.57


def test_too_few_poses_are_refused_with_the_number_needed() -> None:
    rng = np.random.default_rng(7)
    nominal = default_design()
    c = targets_for(nominal, 1, rng)
    # Model 36, one target, tracker frame: 36 - 12 + 6 + 3 = 33 unknowns, 3 per pose.
    assert minimum_point_poses(36, 1, "tracker") == 11
    assert minimum_point_poses(48, 3, "tracker") == 6
    m = measure(nominal, c, Transform.identity(), *poses(nominal, 10, rng))
    with pytest.raises(IdentifiabilityError, match="measure at least 11 distinct poses"):
        identify_points(nominal, c, m, 36, NOISE, "tracker")


def test_point_csv_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    nominal = default_design()
    m = measure(
        nominal, targets_for(nominal, 2, rng), Transform.identity(), *poses(nominal, 5, rng)
    )
    write_point_csv(m, tmp_path / "p.csv")
    back = read_point_csv(tmp_path / "p.csv")
    np.testing.assert_array_equal(back.points, m.points)
    np.testing.assert_array_equal(back.encoders, m.encoders)


def test_cli_identifies_from_a_point_file_and_refuses_the_papers_method(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    c = targets_for(nominal, 1, rng)
    write_point_csv(
        measure(truth, c, frames.base_in_tracker, *poses(nominal, 40, rng)), tmp_path / "p.csv"
    )
    (tmp_path / "n.json").write_text(json.dumps({**design_to_dict(nominal), "targets": c.tolist()}))

    def run(*extra: str) -> tuple[int, str, str]:
        out, err = io.StringIO(), io.StringIO()
        argv = ["identify", "--nominal", str(tmp_path / "n.json"), "--measurements",
                str(tmp_path / "p.csv"), "--out", str(tmp_path / "r.json"), *extra]  # fmt: skip
        return main(argv, out, err), out.getvalue(), err.getvalue()

    code, _, err = run("--frame", "tracker", "--model", "48")
    assert (code, err) == (0, "")
    result = json.loads((tmp_path / "r.json").read_text())
    assert len(result["targets"]) == 1 and "marker_in_platform" not in result
    assert "base_in_tracker" in result and result["model"] == 48
    (tmp_path / "r.json").unlink()
    code, _, err = run("--frame", "tracker", "--method", "paper")
    assert code == 2 and err.count("\n") == 1 and "needs full poses" in err
    assert not (tmp_path / "r.json").exists()
    (tmp_path / "n.json").write_text(json.dumps(design_to_dict(nominal)))
    code, _, err = run("--frame", "tracker")
    assert code == 2 and "no field targets" in err


def test_cli_registers_and_validates_a_later_point_campaign(tmp_path: Path) -> None:
    rng = np.random.default_rng(10)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    first, second = random_frames(nominal, rng), random_frames(nominal, rng, upside_down=True)
    c = targets_for(nominal, 2, rng)
    cal = measure(truth, c, first.base_in_tracker, *poses(nominal, 40, rng))
    held = measure(truth, c, second.base_in_tracker, *poses(nominal, 20, rng))
    write_point_csv(cal, tmp_path / "cal.csv")
    write_point_csv(held, tmp_path / "held.csv")
    c_nominal = c + rng.normal(0.0, 2e-3, c.shape)
    (tmp_path / "n.json").write_text(
        json.dumps({**design_to_dict(nominal), "targets": c_nominal.tolist()})
    )

    def run(*argv: str) -> tuple[int, str, str]:
        out, err = io.StringIO(), io.StringIO()
        return main(list(argv), out, err), out.getvalue(), err.getvalue()

    d = str(tmp_path)
    code, _, err = run("identify", "--nominal", f"{d}/n.json", "--measurements", f"{d}/cal.csv",
                       "--out", f"{d}/r.json", "--frame", "tracker")  # fmt: skip
    assert (code, err) == (0, "")
    code, _, err = run("register", "--geometry", f"{d}/r.json", "--measurements", f"{d}/held.csv",
                       "--out", f"{d}/r2.json")  # fmt: skip
    assert (code, err) == (0, "")
    registered = json.loads((tmp_path / "r2.json").read_text())
    # Noise-free: the held-out points fit the identified geometry after registration.
    assert registered["registration"]["point_rms_m"] <= 1e-11
    assert "residual_rms" not in registered  # the first campaign's figures do not carry over
    code, out, err = run("validate", "--geometry", f"{d}/r.json", "--measurements",
                         f"{d}/held.csv", "--frame", "tracker", "--nominal", f"{d}/n.json",
                         "--out", f"{d}/v.json")  # fmt: skip
    assert (code, err) == (0, "")
    report = json.loads((tmp_path / "v.json").read_text())
    assert report["after"]["point_rms_m"] <= 1e-11 < 1e-5 < report["before"]["point_rms_m"]
    assert "before" in out and "after" in out


def _scale_campaign(scale_error: float) -> tuple[Design, Array, PointMeasurements]:
    """60 poses of three reflectors, leg 3's drive `scale_error` off (10 um points)."""
    nominal = default_design()
    rng = np.random.default_rng(507)
    theta = nominal.to_theta(48)
    theta[42 + 2] += scale_error
    truth = nominal.with_theta(theta)
    c = targets_for(nominal, 3, rng)
    frames = random_frames(nominal, rng)
    noise = PointNoise(10e-6, 0.0, 0.0)
    m = measure(truth, c, frames.base_in_tracker, *poses(nominal, 60, rng), noise, rng)
    return nominal, c, m


@pytest.mark.parametrize("scale_error", [0.0, 0.01])
def test_point_data_get_the_per_leg_trend_test(scale_error: float) -> None:
    nominal, c, m = _scale_campaign(scale_error)
    choice = NoiseChoice(PointNoise(10e-6, 0.0, 1e-9), "given", kind="given")
    result = identify_point_measurements(nominal, c, m, 42, "gls", choice, "points.csv", "tracker")
    trends = [w.message for w in result.warnings if w.code is WarningCode.MODEL_ERROR]
    if scale_error == 0.0:
        assert trends == []  # clean data: the test keeps its false-alarm rate (1e-3)
    else:
        # A 1 % pitch error on leg 3 over +-10 % of the radius of travel: ~100 um of
        # leg length against 10 um points, the slope's t far beyond the critical value.
        assert len(trends) == 1 and "leg 3: residuals follow its displacement" in trends[0]


def test_point_residuals_far_below_a_stated_noise_are_flagged() -> None:
    nominal, c, m = _scale_campaign(0.0)
    exact = dataclasses.replace(m, points=measure(nominal, c, *_frame_and_poses(nominal)).points)
    given = NoiseChoice(PointNoise(10e-6, 0.0, 1e-9), "given", kind="given")
    result = identify_point_measurements(nominal, c, exact, 42, "gls", given, "p.csv", "tracker")
    codes = [w.code for w in result.warnings]
    assert WarningCode.RESIDUALS_TOO_SMALL in codes  # noise-free points, 10 um stated
    assumed = dataclasses.replace(given, assumed=True, kind="assumed")
    again = identify_point_measurements(nominal, c, exact, 42, "gls", assumed, "p.csv", "tracker")
    # An assumed noise claims no level: nothing to say about residuals below it.
    assert WarningCode.RESIDUALS_TOO_SMALL not in [w.code for w in again.warnings]


def _frame_and_poses(nominal: Design) -> tuple[Transform, Array, Array]:
    """_scale_campaign's tracker frame and poses (the same seed, drawn in the same order)."""
    rng = np.random.default_rng(507)
    targets_for(nominal, 3, rng)
    frames = random_frames(nominal, rng)
    return (frames.base_in_tracker, *poses(nominal, 60, rng))
