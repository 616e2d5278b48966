"""Pose planning on the default design (calib.planning.poses): what the plan buys, checked.

The figures are cross-checked against calib.statistics.fisher's Cramer-Rao bound and against
forward kinematics; the plan must beat random sets of the same size from the same box.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError, InputError
from calib.mechanism.design import default_design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import pose_error, rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.planning.candidates import PoseBox, PoseSet, feasible, in_box
from calib.planning.exchange import raw_criterion
from calib.planning.figures import covariances, figures_batch, validation_grams
from calib.planning.information import (
    information_blocks,
    information_space,
    planning_frames,
    pose_sensitivity,
)
from calib.planning.poses import (
    Plan,
    PlanContext,
    PlanOptions,
    evaluate_poses,
    plan_poses,
    planning_context,
)
from calib.statistics.fisher import cramer_rao_bound, point_cramer_rao_bound, whitened_system

Array = NDArray[np.float64]
DESIGN = default_design()
# A realistic box for the 0.2 m stroke: +-80 mm and +-0.2 rad about home; about half of
# it lies inside the stroke less 5 % margins (the rest is cut, not refused).
BOX = PoseBox(0.08, 0.2)
K = 30
# What a plan must buy: both figures at least 1.8 times smaller than the median random set.
GAIN = 1.8


@pytest.fixture(scope="module")
def base() -> tuple[PlanContext, Plan]:
    context = planning_context(DESIGN, PlanOptions(box=BOX, seed=3))
    return context, plan_poses(context, K)


@pytest.fixture(scope="module")
def tracker() -> tuple[PlanContext, Plan]:
    context = planning_context(DESIGN, PlanOptions(box=BOX, frame="tracker", seed=4))
    return context, plan_poses(context, K)


@pytest.mark.parametrize("which", ["base", "tracker"])
def test_plan_beats_the_median_random_set(which: str, request: pytest.FixtureRequest) -> None:
    _, plan = request.getfixturevalue(which)
    f, median = plan.figures, plan.random.median
    assert median.rms_parameter_std / f.rms_parameter_std >= GAIN
    assert median.worst_position_std / f.worst_position_std >= GAIN
    # The 5th percentile is the luckier end of the same distribution.
    assert plan.random.best5.rms_parameter_std <= median.rms_parameter_std
    assert plan.random.best5.worst_position_std <= median.worst_position_std


def test_planned_poses_are_in_the_box_and_the_stroke(base: tuple[PlanContext, Plan]) -> None:
    context, plan = base
    assert len(plan.poses) == K and len(set(plan.exchange.indices.tolist())) == K
    assert np.all(in_box(context.home, BOX, plan.poses))
    assert np.all(feasible(DESIGN, plan.poses, context.options.limits))
    q = inverse_kinematics(DESIGN, plan.poses.positions, plan.poses.rotations)
    assert DESIGN.stroke is not None
    assert np.all((q >= DESIGN.stroke[0]) & (q <= DESIGN.stroke[1]))


def test_parameter_std_is_the_cramer_rao_bound(
    base: tuple[PlanContext, Plan], tracker: tuple[PlanContext, Plan]
) -> None:
    noise = base[0].options.noise
    assert isinstance(noise, PoseNoise)
    p, R = base[1].poses.positions, base[1].poses.rotations
    crb = cramer_rao_bound(DESIGN, p, R, noise, 36)
    # Two computations (QR of the whitened Jacobian vs Cholesky of the information)
    # agree to cond(F) eps ~ 1e-12.
    assert base[1].figures.rms_parameter_std == pytest.approx(
        np.sqrt(np.mean(np.diag(crb))), rel=1e-9
    )
    p, R = tracker[1].poses.positions, tracker[1].poses.rotations
    crb = cramer_rao_bound(DESIGN, p, R, noise, 36, planning_frames(DESIGN), reference=DESIGN)
    assert tracker[1].figures.rms_parameter_std == pytest.approx(
        np.sqrt(np.mean(np.diag(crb))), rel=1e-9
    )


def test_pose_sensitivity_is_the_forward_kinematics_derivative(
    base: tuple[PlanContext, Plan],
) -> None:
    rng = np.random.default_rng(5)
    context = base[0]
    poses = context.candidates.poses.subset(np.arange(5))
    S = pose_sensitivity(context.space, poses)
    q = inverse_kinematics(DESIGN, poses.positions, poses.rotations)
    step = rng.normal(size=36)
    step *= 1e-6 / np.linalg.norm(step)  # [m]: FK error 1e-13 m is 1e-7 of the change
    theta = DESIGN.to_theta(36)
    ends = []
    for sign in (1.0, -1.0):
        fk = forward_kinematics(
            DESIGN.with_theta(theta + sign * step), q, poses.positions, poses.rotations
        )
        fk.raise_on_failure()
        ends.append(pose_error(fk.positions, fk.rotations, poses.positions, poses.rotations))
    central = (ends[0] - ends[1]) / 2
    predicted = S @ step
    # Central differences: O(|step|^2) curvature terms, ~1e-6 of the change, plus the
    # FK tolerance; 1e-4 of the largest component bounds both with room.
    np.testing.assert_allclose(central, predicted, rtol=0, atol=1e-4 * np.abs(predicted).max())


def test_figures_are_per_pose_traces_of_the_predicted_covariance() -> None:
    rng = np.random.default_rng(6)
    context = planning_context(DESIGN, PlanOptions(box=BOX, candidates=60, validation=20))
    poses = context.candidates.poses.subset(np.arange(8))
    S = pose_sensitivity(context.space, poses)
    X = rng.normal(size=(40, 36))
    cov = np.asarray(np.linalg.inv(X.T @ X), dtype=np.float64)
    row = figures_batch(context.space, cov[None], validation_grams(S))[0]
    pose_cov = S @ cov @ np.swapaxes(S, 1, 2)
    pos = np.trace(pose_cov[:, :3, :3], axis1=1, axis2=2)
    rot = np.trace(pose_cov[:, 3:, 3:], axis1=1, axis2=2)
    expected = [np.sqrt(np.mean(np.diag(cov))), np.nan, np.sqrt(pos.max()), np.sqrt(pos.mean())]
    expected += [np.sqrt(rot.max()), np.sqrt(rot.mean())]
    np.testing.assert_allclose(row, expected, rtol=1e-12)


def test_a_singular_information_gives_infinite_figures() -> None:
    F = np.stack([np.eye(4), np.diag([1.0, 1.0, 1.0, 0.0])])
    cov = covariances(F)
    assert np.all(np.isfinite(cov[0])) and np.all(np.isinf(cov[1]))


@pytest.mark.slow
def test_each_criterion_wins_on_its_own_objective(base: tuple[PlanContext, Plan]) -> None:
    context_d, plan_d = base
    options = PlanOptions(box=BOX, seed=3, criterion="a")
    context = planning_context(DESIGN, options)
    plan_a = plan_poses(context, K)
    # Same seed: the same candidates and criterion poses, so the objectives compare.
    assert np.array_equal(context.blocks, context_d.blocks)
    blocks, weight = context.blocks, context.weight
    a_of = [raw_criterion(blocks, p.exchange.indices, "a", weight) for p in (plan_a, plan_d)]
    d_of = [raw_criterion(blocks, p.exchange.indices, "d") for p in (plan_a, plan_d)]
    assert a_of[0] < a_of[1] and d_of[1] > d_of[0]
    assert plan_a.random.median.worst_position_std / plan_a.figures.worst_position_std >= GAIN


def test_evaluation_reports_the_observability_of_the_whitened_jacobian(
    base: tuple[PlanContext, Plan],
) -> None:
    context, plan = base
    noise = context.options.noise
    assert isinstance(noise, PoseNoise)
    ev = evaluate_poses(context, plan.poses, "planned")
    W = whitened_system(DESIGN, plan.poses.positions, plan.poses.rotations, noise, 36)
    s = np.linalg.svd(W, compute_uv=False)
    o = ev.observability
    assert (o.poses, o.parameters) == (K, 36)
    assert o.o1 == pytest.approx(np.exp(np.mean(np.log(s))) / np.sqrt(K), rel=1e-9)
    assert o.o2 == pytest.approx(s[-1] / s[0], rel=1e-9)
    assert o.o3 == pytest.approx(s[-1], rel=1e-9)
    assert o.o4 == pytest.approx(s[-1] ** 2 / s[0], rel=1e-9)
    assert o.condition_number == pytest.approx(s[0] / s[-1], rel=1e-9)
    crb = cramer_rao_bound(DESIGN, plan.poses.positions, plan.poses.rotations, noise, 36)
    # O5 is 1 / trace of the bound: the A-optimality criterion.
    assert o.o5 == pytest.approx(1.0 / np.trace(crb), rel=1e-9)
    values, vectors = np.linalg.eigh(crb)
    assert ev.weakest[0].std == pytest.approx(np.sqrt(values[-1]), rel=1e-9)
    assert abs(ev.weakest[0].vector @ vectors[:, -1]) == pytest.approx(1.0, abs=1e-9)
    assert [d.std for d in ev.weakest] == sorted((d.std for d in ev.weakest), reverse=True)
    assert any(name in ev.weakest[0].description for name in ("a1", "b1", "a2", "b2", "a3"))
    assert ev.figures.to_dict() == plan.figures.to_dict()
    assert (ev.outside_box, ev.infeasible) == (0, 0)


def test_translation_only_poses_are_named_unidentifiable(base: tuple[PlanContext, Plan]) -> None:
    context = base[0]
    rng = np.random.default_rng(7)
    p = context.home[0] + rng.uniform(-0.05, 0.05, (20, 3))
    R = np.broadcast_to(context.home[1], (20, 3, 3))
    with pytest.raises(IdentifiabilityError, match=r"unidentifiable parameter direction.*a1x"):
        evaluate_poses(context, PoseSet(p, R), "flat.csv")


def test_evaluation_counts_poses_outside_the_box() -> None:
    context = planning_context(
        DESIGN, PlanOptions(box=PoseBox(0.02, 0.05), candidates=200, random_sets=20)
    )
    rng = np.random.default_rng(8)
    p = context.home[0] + rng.uniform(-0.04, 0.04, (30, 3))
    R = rotvec_to_matrix(rng.uniform(-0.1, 0.1, (30, 3))) @ context.home[1]
    poses = PoseSet(p, R)
    ev = evaluate_poses(context, poses, "wide.csv")
    expected = int(np.sum(~in_box(context.home, context.options.box, poses)))
    assert ev.outside_box == expected > 20  # nearly all leave a box half as wide


def test_noise_that_cannot_weight_is_refused() -> None:
    from calib.errors import CalibError

    with pytest.raises(CalibError, match="cannot weight"):
        planning_context(DESIGN, PlanOptions(noise=PoseNoise(1e-5, 0.0, 0.0), candidates=50))


def test_an_information_space_with_noise_of_the_other_tracker_is_refused() -> None:
    home = planning_context(DESIGN, PlanOptions(candidates=50, random_sets=5)).home
    poses = PoseSet(home[0][None], home[1][None])
    space = information_space(DESIGN, PoseNoise(1e-5, 5e-5), 36, "base")
    mixed = dataclasses.replace(space, noise=PointNoise(10e-6, 0.0, 1e-6))
    with pytest.raises(InputError, match="no targets and a PointNoise"):
        information_blocks(mixed, poses)
    assert information_blocks(space, poses).shape == (1, 6, 36)


TARGETS = np.array([[0.1, 0.0, 0.05], [-0.05, 0.087, 0.05], [-0.05, -0.087, 0.05]])  # [m]


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_point_tracker_plan_is_scored_by_the_point_bound(frame: str) -> None:
    noise = PointNoise(10e-6, 0.0, 1e-6)
    options = PlanOptions(box=BOX, tracker="points", noise=noise, frame=frame, seed=9)
    context = planning_context(DESIGN, options, targets=TARGETS)
    assert context.space.rows == 9 and context.blocks.shape[1] == 9
    plan = plan_poses(context, K)
    tb = planning_frames(DESIGN).base_in_tracker if frame == "tracker" else None
    p, R = plan.poses.positions, plan.poses.rotations
    crb = point_cramer_rao_bound(DESIGN, TARGETS, p, R, noise, 36, tb, reference=DESIGN)
    assert plan.figures.rms_parameter_std == pytest.approx(np.sqrt(np.mean(np.diag(crb))), rel=1e-9)
    median = plan.random.median
    assert median.rms_parameter_std / plan.figures.rms_parameter_std >= GAIN
    assert median.worst_position_std / plan.figures.worst_position_std >= GAIN
    assert np.all(in_box(context.home, BOX, plan.poses))


def test_point_tracker_needs_targets_and_point_noise() -> None:
    with pytest.raises(InputError, match="needs a PointNoise"):
        PlanOptions(tracker="points")
    with pytest.raises(InputError, match="nominal targets"):
        planning_context(DESIGN, PlanOptions(tracker="points", noise=PointNoise(1e-5)))
