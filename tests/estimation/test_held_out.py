"""The one held-out flow (calib.estimation.validation.evaluate) on both instruments."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError
from calib.estimation.held_out import Holdout, PointRegistration
from calib.estimation.point_problem import PointObservations
from calib.estimation.pose_model import PoseObservations
from calib.estimation.validation import evaluate
from calib.mechanism.design import default_design
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from tests.point_data import measure, targets_for
from tests.tracker_data import campaign, perturbed, poses, random_frames

POSE_NOISE = PoseNoise(10e-6, 50e-6, 1e-6)
POINT_NOISE = PointNoise(10e-6, 0.0, 1e-6)


def test_pose_data_register_the_frames_and_add_the_pose_errors() -> None:
    rng = np.random.default_rng(41)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    m = campaign(truth, frames, *poses(nominal, 25, rng), POSE_NOISE, rng)
    at_truth = evaluate(PoseObservations(truth, m, 36, POSE_NOISE, True))
    assert isinstance(at_truth, Holdout) and at_truth.frames is not None
    # At the true geometry the registered frames are the true ones, to the noise.
    assert (
        np.linalg.norm(at_truth.frames.base_in_tracker.position - frames.base_in_tracker.position)
        < 1e-4
    )
    chi2_dof = float(np.sum(at_truth.whitened**2)) / (at_truth.whitened.size - 12)
    assert 0.5 < chi2_dof < 1.6
    # The pose errors are the pose model's own figure: forward kinematics of the legs.
    assert at_truth.pose_errors.shape == (25, 6)
    assert np.sqrt(np.mean(at_truth.pose_errors[:, :3] ** 2)) < 1e-4
    # The registration moves the frame columns only: the model's other columns change
    # nothing, to the last digit.
    again = evaluate(PoseObservations(truth, m, 48, POSE_NOISE, True))
    assert np.array_equal(again.leg_residuals, at_truth.leg_residuals)
    assert np.array_equal(again.whitened, at_truth.whitened)
    at_nominal = evaluate(PoseObservations(nominal, m, 36, POSE_NOISE, True))
    assert at_nominal.rms > 3 * at_truth.rms


def test_point_data_register_the_tracker() -> None:
    rng = np.random.default_rng(42)
    nominal = default_design()
    truth = perturbed(nominal, 42, rng)
    c = targets_for(nominal, 3, rng)
    tb = Transform(np.array([1.5, -0.4, 0.8]), rotvec_to_matrix([0.3, -0.2, 1.1]))
    m = measure(truth, c, tb, *poses(nominal, 20, rng), POINT_NOISE, rng)
    held = evaluate(PointObservations(truth, m, 36, POINT_NOISE, c, True))
    assert isinstance(held, PointRegistration) and held.iterations > 0
    assert np.linalg.norm(held.base_in_tracker.position - tb.position) < 1e-4
    chi2_dof = float(np.sum(held.whitened**2)) / (held.whitened.size - 6)
    assert 0.5 < chi2_dof < 1.6
    again = evaluate(PointObservations(truth, m, 42, POINT_NOISE, c, True))
    assert np.array_equal(again.residuals, held.residuals)
    # Points in millimetres miss any geometry: named before any registration.
    mm = type(m)(m.points * 1e3, m.encoders)
    with pytest.raises(InputError, match="the points miss the geometry"):
        evaluate(PointObservations(truth, mm, 36, POINT_NOISE, c, True))
