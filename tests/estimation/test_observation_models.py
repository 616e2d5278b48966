"""The observation-model contract every instrument keeps (calib.estimation.observation):
the Jacobian is the derivative along the model's own update, and moving an estimate into
the gauge changes no residual."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from calib.estimation.observation import ObservationModel
from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.pose_model import PoseObservations
from calib.estimation.problem import Estimate
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from tests.point_data import measure, targets_for
from tests.tracker_data import campaign, perturbed, poses, random_frames

BASE = Frames(Transform.identity(), Transform.identity())


def _pose_case(tracker: bool) -> tuple[ObservationModel[Any, Any], Any]:
    """Eight poses of a perturbed machine (tracker frame, or the base frame itself) and
    an estimate away from the truth."""
    rng = np.random.default_rng(71)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    frames = random_frames(nominal, rng)
    m = campaign(truth, frames if tracker else BASE, *poses(nominal, 8, rng))
    obs = PoseObservations(nominal, m, 48, PoseNoise(10e-6, 50e-6, 1e-6), tracker=tracker)
    return obs, Estimate(perturbed(nominal, 48, rng), frames if tracker else None)


def _point_case(tracker: bool) -> tuple[ObservationModel[Any, Any], Any]:
    """Eight poses of three reflectors (tracker or base frame) and an estimate away."""
    rng = np.random.default_rng(72)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    c = targets_for(nominal, 3, rng)
    tb = random_frames(nominal, rng).base_in_tracker
    m = measure(truth, c, tb if tracker else Transform.identity(), *poses(nominal, 8, rng))
    obs = PointObservations(nominal, m, 48, PointNoise(10e-6, 0.0, 1e-6), c, tracker)
    return obs, PointEstimate(perturbed(nominal, 48, rng), tb if tracker else None, c + 1e-3)


CASES = {
    "pose, base frame": lambda: _pose_case(False),
    "pose, tracker frame": lambda: _pose_case(True),
    "points, base frame": lambda: _point_case(False),
    "points, tracker frame": lambda: _point_case(True),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_jacobian_is_the_derivative_along_the_update(case: str) -> None:
    obs, at = CASES[case]()
    lin = obs.linearise(at)
    P = len(obs.names)
    assert lin.jacobian.shape[-1] == P == obs.model + obs.instrument_unknowns
    h = 1e-6
    fd = np.empty_like(lin.jacobian)
    for k in range(P):
        e = np.zeros(P)
        e[k] = h
        up, down = (obs.linearise(obs.update(at, s * e)).residuals for s in (1.0, -1.0))
        fd[..., k] = (up - down) / (2 * h)
    # Central differences: h^2 |r'''| / 6 ~ 1e-12 plus the forward kinematics' tolerance
    # (1e-13 m, point data) over h: ~1e-7 at worst; a wrong sign or lever arm is O(1).
    np.testing.assert_allclose(lin.jacobian, fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("case", sorted(CASES))
def test_moving_into_the_gauge_changes_no_residual(case: str) -> None:
    obs, at = CASES[case]()
    before = obs.linearise(at)
    moved, after = obs.regauge(at, before)
    # A change of base and platform frame moves joints, frames and targets together: the
    # predicted measurements are the same to round-off of metre-scale coordinates.
    np.testing.assert_allclose(after.residuals, before.residuals, rtol=0, atol=1e-12)
    U = obs.gauge_basis()
    if U is None:  # pose data in the base frame: no gauge, nothing moves
        assert moved is at
        return
    # The gauge basis spans steps the gauge conditions allow: orthonormal, and the gauge
    # directions (12, or the platform's 6 for points in the base frame) removed.
    np.testing.assert_allclose(U.T @ U, np.eye(U.shape[1]), rtol=0, atol=1e-12)
    removed = len(obs.names) - U.shape[1]
    assert removed == (6 if case == "points, base frame" else 12)
