"""Candidate poses of the planner (calib.planning.candidates): inside the box and the stroke."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import InputError, WorkspaceError
from calib.mechanism.design import default_design
from calib.mechanism.fk import condition_numbers, home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.planning.candidates import (
    FACE_FRACTION,
    MAX_BOX_ROTATION,
    CandidateLimits,
    PoseBox,
    box_coordinates,
    in_box,
    sample_box,
    sample_candidates,
)
from tests.designs import DESIGNS

# A half-width the stroke lets through in part on every test design: 40 % of the stroke.
BOX_OF_STROKE = 0.4


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_candidates_are_inside_the_box_and_the_stroke(name: str) -> None:
    design = DESIGNS[name]
    assert design.stroke is not None
    lo, hi = design.stroke
    box = PoseBox(BOX_OF_STROKE * (hi - lo), 0.2)
    limits = CandidateLimits(stroke_margin=0.05, max_condition=30.0)
    home = home_pose(design)
    cand = sample_candidates(design, box, limits, 400, np.random.default_rng(1), home)
    poses = cand.poses
    assert len(poses) == 400 and cand.uniform == 400 - round(FACE_FRACTION * 400)
    c = box_coordinates(home, poses)
    # Face coordinates are set to exactly +-half-width; the rotation vector comes back
    # from the matrix to a few ulps of the angle.
    assert np.all(np.abs(c[:, :3]) <= box.translation * (1 + 1e-12))
    assert np.all(np.abs(c[:, 3:]) <= box.rotation * (1 + 1e-12))
    assert np.all(in_box(home, box, poses))
    q = inverse_kinematics(design, poses.positions, poses.rotations)
    margin = 0.05 * (hi - lo)
    assert np.all(q >= lo + margin) and np.all(q <= hi - margin)
    assert np.all(condition_numbers(design, poses.positions, poses.rotations) <= 30.0)
    # Uniform draws put no coordinate on a face (probability zero). Face draws leave all
    # six off the faces with probability 1/64 a priori; the stroke rejects face
    # coordinates more often, but most kept face draws still have one.
    on_face = np.any(
        np.isclose(np.abs(c), np.r_[[box.translation] * 3, [box.rotation] * 3], rtol=1e-9), axis=1
    )
    assert not np.any(on_face[: cand.uniform])
    assert np.mean(on_face[cand.uniform :]) > 0.5


def test_uniform_draws_fill_the_feasible_box() -> None:
    design = default_design()
    box = PoseBox(0.03, 0.05)  # small enough to be feasible everywhere
    home = home_pose(design)
    poses = sample_box(design, box, CandidateLimits(), 4000, np.random.default_rng(2), home)
    c = box_coordinates(home, poses) / np.r_[[box.translation] * 3, [box.rotation] * 3]
    # Uniform on [-1, 1]: mean 0 with std 1/sqrt(3 n) and variance 1/3 (4.5 sd bands).
    n = len(poses)
    assert np.all(np.abs(c.mean(axis=0)) < 4.5 / np.sqrt(3 * n))
    assert np.all(np.abs(c.var(axis=0) - 1 / 3) < 4.5 * np.sqrt(4 / 45 / n))


def test_sampling_is_reproducible_from_the_seed() -> None:
    design = default_design()
    box = PoseBox(0.08, 0.2)
    a = sample_candidates(design, box, CandidateLimits(), 100, np.random.default_rng(3))
    b = sample_candidates(design, box, CandidateLimits(), 100, np.random.default_rng(3))
    assert np.array_equal(a.poses.positions, b.poses.positions)
    assert np.array_equal(a.poses.rotations, b.poses.rotations)


def test_a_box_beyond_the_stroke_is_refused() -> None:
    design = DESIGNS["micro"]  # 10 mm stroke: a box of +-0.5 m leaves it everywhere
    with pytest.raises(WorkspaceError, match=r"reduce --translation or --rotation"):
        sample_box(design, PoseBox(0.5, 0.2), CandidateLimits(), 10, np.random.default_rng(4))


def test_bad_boxes_and_limits_are_refused() -> None:
    with pytest.raises(InputError, match="translation"):
        PoseBox(0.0, 0.1)
    with pytest.raises(InputError, match="rotation"):
        PoseBox(0.05, MAX_BOX_ROTATION)
    with pytest.raises(InputError, match="rotation"):
        PoseBox(0.05, float("nan"))
    with pytest.raises(InputError, match="stroke margin"):
        CandidateLimits(stroke_margin=0.5)
    with pytest.raises(InputError, match="condition limit"):
        CandidateLimits(max_condition=0.5)
