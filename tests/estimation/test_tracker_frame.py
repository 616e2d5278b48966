"""Identification in the tracker's frame: Jacobians, registration, gauge, noise-free recovery."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError
from calib.estimation.alternation import identify_paper_tracker
from calib.estimation.gauge import frames_in_gauge, kabsch, to_gauge
from calib.estimation.gls import identify_gls
from calib.estimation.pose_model import register_frames
from calib.estimation.problem import linearise, update_frames
from calib.estimation.registration import closed_form_frames
from calib.mechanism.design import Design, Model, default_design
from calib.mechanism.frames import Frames
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise
from tests.designs import DESIGNS
from tests.tracker_data import campaign, perturbed, poses, radius, random_frames

Array = NDArray[np.float64]
NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def frame_errors(frames: Frames, reference: Frames) -> float:
    """Largest position [m] and rotation-matrix entry difference of both frames."""
    out = 0.0
    for name in ("base_in_tracker", "marker_in_platform"):
        a, b = getattr(frames, name), getattr(reference, name)
        out = max(
            out,
            float(np.abs(a.position - b.position).max()),
            float(np.abs(a.rotation - b.rotation).max()),
        )
    return out


@pytest.mark.parametrize("with_frames", [False, True])
def test_jacobian_matches_central_differences(with_frames: bool) -> None:
    rng = np.random.default_rng(3)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng) if with_frames else None
    p, R = poses(nominal, 8, rng)
    m = campaign(truth, frames or Frames.identity(), p, R)
    design = perturbed(nominal, 48, rng)  # away from the solution: residuals non-zero
    lin = linearise(design, m, 48, NOISE, frames)
    theta = design.to_theta(48)
    h = 1e-6
    J_fd = np.empty_like(lin.jacobian)
    for k in range(lin.jacobian.shape[-1]):
        e = np.zeros(lin.jacobian.shape[-1])
        e[k] = h
        r = []
        for sign in (1.0, -1.0):
            d = design.with_theta(theta + sign * e[:48])
            f = None if frames is None else update_frames(frames, sign * e[48:])
            r.append(linearise(d, m, 48, NOISE, f).residuals)
        J_fd[..., k] = (r[0] - r[1]) / (2 * h)
    # Central differences err by h^2/6 |r'''| ~ 1e-12 (second derivatives ~1/m) plus
    # round-off eps |r| / h ~ 1e-10: 1e-8 bounds both with a wide margin, while a sign or
    # lever-arm mistake would show at O(1).
    np.testing.assert_allclose(lin.jacobian, J_fd, rtol=0, atol=1e-8)
    # The whitened Jacobian is L^-1 J, pose by pose.
    W = np.linalg.solve(lin.cholesky, lin.jacobian)
    np.testing.assert_allclose(lin.whitened_jacobian, W, rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("model", [36, 42, 48])
@pytest.mark.parametrize("name", sorted(DESIGNS))
@pytest.mark.parametrize("upside_down", [False, True])
def test_noise_free_recovery_of_gauge_fixed_parameters_and_frames(
    name: str, model: Model, upside_down: bool
) -> None:
    nominal = DESIGNS[name]
    rng = np.random.default_rng(1000 + model + 7 * upside_down)
    truth = perturbed(nominal, model, rng)
    frames = random_frames(nominal, rng, upside_down)
    if upside_down:
        assert frames.base_in_tracker.rotation[2, 2] < 0
    m = campaign(truth, frames, *poses(nominal, 60, rng))
    result = identify_gls(nominal, m, model, NOISE, frame="tracker")
    assert result.status == "converged" and result.frames is not None
    truth_g, G, H = to_gauge(truth, nominal)
    # Round-off floor as for the base frame (tests/estimation/test_gls.py): residual round-off of
    # eps x leg length, amplified by the gauge-fixed gain (condition number < 1e4):
    # 1e-12 (m, rad, scale) for every size here (measured: <= 1e-13).
    assert np.abs(result.theta - truth_g.to_theta(model)).max() <= 1e-12
    assert frame_errors(result.frames, frames_in_gauge(frames, G, H)) <= 1e-12
    # The result is in the gauge: its joints best fit the nominal ones already.
    for got, ref in (
        (result.design.base_joints, nominal.base_joints),
        (result.design.platform_joints, nominal.platform_joints),
    ):
        T = kabsch(got, ref)
        assert np.abs(T.rotation - np.eye(3)).max() <= 1e-13
        assert np.abs(T.position).max() <= 1e-13 * max(1.0, radius(nominal))


def test_closed_form_registration_is_exact_with_the_true_geometry() -> None:
    rng = np.random.default_rng(8)
    nominal = default_design()
    frames = random_frames(nominal, rng, upside_down=True)
    m = campaign(nominal, frames, *poses(nominal, 30, rng))
    # Hand-eye closed form with the exact FK: round-off only (poses known to ~1e-13 m).
    assert frame_errors(closed_form_frames(nominal, m, "m"), frames) <= 1e-9
    reg = register_frames(nominal, m, NOISE)
    assert reg.status == "converged"
    assert frame_errors(reg.frames, frames) <= 1e-12


def test_closed_form_registration_starts_close_from_the_nominal() -> None:
    rng = np.random.default_rng(9)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    m = campaign(truth, frames, *poses(nominal, 40, rng))
    start = closed_form_frames(nominal, m, "m")
    # 0.3 mm joint and 1e-3 scale errors shift the nominal FK by ~1 mm and ~5 mrad: the
    # start sits that close, well inside Gauss-Newton's basin (the platform radius).
    err = frame_errors(start, frames)
    assert err < 0.02


def test_rotation_about_one_axis_cannot_register() -> None:
    rng = np.random.default_rng(4)
    nominal = default_design()
    p, R = poses(nominal, 20, rng)
    R = rotvec_to_matrix(np.outer(rng.uniform(-0.2, 0.2, 20), [0.0, 0.0, 1.0])) @ R[:1]
    m = campaign(nominal, random_frames(nominal, rng), p, R)
    with pytest.raises(IdentifiabilityError, match="rotate about one axis only"):
        closed_form_frames(nominal, m, "m.csv")


@pytest.mark.parametrize("model", [36, 48])
def test_the_papers_method_alternates_with_registration(model: Model) -> None:
    rng = np.random.default_rng(30 + model)
    nominal = default_design()
    truth = perturbed(nominal, model, rng)
    frames = random_frames(nominal, rng)
    m = campaign(truth, frames, *poses(nominal, 60, rng))
    result = identify_paper_tracker(nominal, m, model, NOISE)
    truth_g, G, H = to_gauge(truth, nominal)
    assert result.status == "converged" and result.frames is not None
    assert np.abs(result.theta - truth_g.to_theta(model)).max() <= 1e-12
    assert frame_errors(result.frames, frames_in_gauge(frames, G, H)) <= 1e-12
    assert any("alternated with registration" in n for n in result.notes)


def test_base_frame_gives_the_same_answer_as_before_with_identity_frames() -> None:
    rng = np.random.default_rng(12)
    nominal: Design = default_design()
    truth = perturbed(nominal, 42, rng)
    m = campaign(truth, Frames.identity(), *poses(nominal, 40, rng))
    base = identify_gls(nominal, m, 42, NOISE)
    assert base.frames is None
    assert np.abs(base.theta - truth.to_theta(42)).max() <= 1e-12
