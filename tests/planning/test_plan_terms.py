"""Pose planning with non-geometric terms (calib.planning.terms, ordering, term_plan).

Backlash: both approach directions on every leg, the directions those of the row order
(each row's move from the previous one, the first from home), the extended information
full rank with the plan's directions and singular with one direction on a leg. The plan's
figures are checked against an identification: GLS with the terms on a noise-free
campaign of the planned rows gives the same parameter std as the plan predicts.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from calib.errors import IdentifiabilityError, InputError
from calib.estimation.terms_gls import TermModel, identify_gls_terms
from calib.files.plan_csv import write_plan
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.terms import Covariates, TermSettings
from calib.observations.noise import PoseNoise
from calib.observations.poses import read_csv
from calib.planning.candidates import PoseBox
from calib.planning.information import ups_space
from calib.planning.ordering import order_poses
from calib.planning.poses import Plan, PlanContext, PlanOptions, plan_poses, planning_context
from calib.planning.term_plan import check_terms_identifiable, ordered_blocks, plan_terms
from calib.planning.terms import move_directions, term_plan_options, with_backlash
from tests.terms_data import SETTINGS, term_campaign
from tests.tracker_data import perturbed

DESIGN = default_design()
BOX = PoseBox(0.08, 0.2)
K = 30
NOISE = PoseNoise(1e-5, 5e-5, 1e-6)


def _context(terms: str, levels: tuple[float, ...] = (), frame: str = "base") -> PlanContext:
    options = term_plan_options(terms, SETTINGS, "nominal", levels)
    return planning_context(
        DESIGN, PlanOptions(box=BOX, noise=NOISE, model=48, frame=frame, seed=5, terms=options)
    )


@pytest.fixture(scope="module")
def backlash() -> tuple[PlanContext, Plan]:
    context = _context("backlash")
    return context, plan_poses(context, K)


@pytest.fixture(scope="module")
def both() -> tuple[PlanContext, Plan]:
    context = _context("backlash,compliance", (0.0, 0.5, 1.0))
    return context, plan_poses(context, K)


def _legs_in_row_order(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    legs = inverse_kinematics(DESIGN, plan.poses.positions, plan.poses.rotations)
    p0, R0 = home_pose(DESIGN)
    return legs, inverse_kinematics(DESIGN, p0[None], R0[None])[0]


def test_both_directions_on_every_leg_and_those_of_the_row_order(
    backlash: tuple[PlanContext, Plan], tmp_path: Path
) -> None:
    _, plan = backlash
    t = plan.terms
    assert t is not None and t.directions is not None and t.ordering is not None
    d = t.directions
    assert np.all(np.sum(d > 0, axis=0) >= 2) and np.all(np.sum(d < 0, axis=0) >= 2), d
    assert t.ordering.one_sided == () and t.ordering.short_moves == 0
    legs, home = _legs_in_row_order(plan)
    step = legs - np.vstack([home, legs[:-1]])
    np.testing.assert_array_equal(d, np.where(step >= 0, 1.0, -1.0))
    assert np.all(np.abs(step) >= t.options.min_move)
    # The plan CSV carries them, in the same row order.
    write_plan(tmp_path / "p.csv", DESIGN, plan.poses, {"poses": K}, Covariates(None, d, None))
    m = read_csv(tmp_path / "p.csv")
    assert m.covariates is not None and m.covariates.direction is not None
    np.testing.assert_array_equal(m.covariates.direction, d)
    np.testing.assert_allclose(m.encoders, legs, rtol=0, atol=1e-15)


def test_extended_information_full_rank_with_the_plan_singular_with_one_direction(
    backlash: tuple[PlanContext, Plan],
) -> None:
    context, plan = backlash
    t, tc = plan.terms, context.terms
    assert t is not None and tc is not None and t.directions is not None
    p = context.space.size
    blocks, _ = ordered_blocks(tc, t.rows, p, t.options)
    flat = blocks.reshape(-1, blocks.shape[-1])
    s = np.linalg.svd(flat, compute_uv=False)
    assert flat.shape[1] == 48 + 6 and s[-1] / s[0] > 1e-6, s[-1] / s[0]
    check_terms_identifiable(ups_space(context.space), t.options, blocks, "plan")
    one_sided = t.directions.copy()
    one_sided[:, 2] = 1.0  # leg 3 always approached outward: h_3 is its offset L0_3
    singular = with_backlash(tc.blocks[t.rows], tc.whitening[t.rows], one_sided, p)
    s1 = np.linalg.svd(singular.reshape(-1, singular.shape[-1]), compute_uv=False)
    assert s1[-1] / s1[0] < 1e-13, s1[-1] / s1[0]
    with pytest.raises(IdentifiabilityError, match="h_3"):
        check_terms_identifiable(ups_space(context.space), t.options, singular, "one direction")


def test_ordering_improves_the_backlash_information_over_the_exchange_order(
    backlash: tuple[PlanContext, Plan],
) -> None:
    context, plan = backlash
    t, tc = plan.terms, context.terms
    assert t is not None and tc is not None and t.ordering is not None
    p = context.space.size
    chosen = plan.exchange.indices

    def logdet(rows: np.ndarray) -> float:
        blocks, _ = ordered_blocks(tc, rows, p, t.options)
        flat = blocks.reshape(-1, blocks.shape[-1])
        return float(np.linalg.slogdet(flat.T @ flat)[1])

    assert logdet(t.rows) > logdet(chosen) + 0.5, (logdet(t.rows), logdet(chosen))
    # The ordering's Schur complement is the extended log det less the rest's.
    rest = tc.blocks[t.rows].reshape(-1, p)
    expected = logdet(t.rows) - float(np.linalg.slogdet(rest.T @ rest)[1])
    np.testing.assert_allclose(t.ordering.logdet, expected, rtol=1e-9)


def test_ordering_keeps_payload_groups_and_names_a_leg_it_cannot_turn() -> None:
    rng = np.random.default_rng(8)
    legs = np.zeros((6, 6))
    legs[:, :5] = rng.uniform(-0.05, 0.05, (6, 5))
    legs[:, 5] = 0.03  # leg 6 stands still: one direction (from home) whatever the order
    blocks = rng.standard_normal((6, 6, 3))
    blocks[:, :, 0] = 0.0
    blocks[:, 5, 0] = 1.0  # leg 6's offset: a one-sided backlash is this column
    whitening = np.broadcast_to(np.eye(6), (6, 6, 6)).copy()
    groups = np.array([1, 0, 1, 0, 1, 0], dtype=np.intp)
    found = order_poses(blocks, whitening, legs, np.full(6, -0.1), groups, 1e-3, rng)
    assert list(groups[found.order]) == [0, 0, 0, 1, 1, 1]
    assert found.one_sided == (6,) and np.isneginf(found.logdet)
    assert found.short_moves == 5  # leg 6 does not move between the rows
    d, _ = move_directions(legs[found.order], np.full(6, -0.1))
    np.testing.assert_array_equal(found.directions, d)


def test_plan_std_is_the_identification_std_of_the_planned_campaign(
    both: tuple[PlanContext, Plan],
) -> None:
    context, plan = both
    t = plan.terms
    assert t is not None and t.mass is not None and t.directions is not None
    assert set(np.unique(t.mass)) <= {0.0, 100.0, 200.0} and np.all(np.diff(t.mass) >= 0)
    rng = np.random.default_rng(9)
    truth = perturbed(DESIGN, 48, rng)
    coeffs = {"backlash": rng.uniform(5e-6, 3e-5, 6), "compliance": rng.uniform(1e-9, 5e-9, 6)}
    cov = Covariates(None, t.directions, t.mass)
    p, R = plan.poses.positions, plan.poses.rotations
    m = term_campaign(truth, coeffs, p, R, cov)
    tm = TermModel(("backlash", "compliance"), SETTINGS)
    result = identify_gls_terms(DESIGN, m, 48, NOISE, tm)
    std = result.parameter_std
    for k, (term, value) in enumerate(t.figures.rms_std):
        identified = float(np.sqrt(np.mean(std[48 + 6 * k : 54 + 6 * k] ** 2)))
        # The plan linearises at the nominal, the fit at the truth (errors ~1e-3 of a leg).
        np.testing.assert_allclose(identified, value, rtol=5e-3, err_msg=term)
    length = float(np.sqrt(np.mean(std[:42] ** 2)))
    np.testing.assert_allclose(length, plan.figures.rms_parameter_std, rtol=5e-3)
    # The figures cover the terms: the geometry alone would be known better.
    plain = plan_poses(dataclasses.replace(context, terms=None), K)
    assert plain.figures.rms_parameter_std < plan.figures.rms_parameter_std


def test_the_plan_beats_random_sets_on_the_terms(both: tuple[PlanContext, Plan]) -> None:
    _, plan = both
    t = plan.terms
    assert t is not None
    for (term, mine), (_, median) in zip(t.figures.rms_std, t.random_median.rms_std, strict=True):
        assert mine < median, (term, mine, median)
    assert plan.figures.worst_position_std < plan.random.median.worst_position_std


def test_compliance_in_the_tracker_frame_covers_the_terms() -> None:
    context = _context("compliance", frame="tracker")
    plan = plan_poses(context, 24)
    t = plan.terms
    assert t is not None and t.directions is None and t.mass is None
    assert np.isfinite(t.figures.rms_std[0][1]) and t.figures.rms_std[0][0] == "compliance"


@pytest.mark.parametrize(
    ("terms", "settings", "levels", "needle"),
    [
        ("thermal,backlash", SETTINGS, (), "not known before"),
        ("compliance", TermSettings(), (), '"load"'),
        ("backlash", SETTINGS, (0.0, 1.0), "--payload-levels: only with --terms compliance"),
        ("compliance", SETTINGS, (0.5, 0.5), "distinct"),
        ("friction", SETTINGS, (), "unknown term"),
    ],
)
def test_terms_that_cannot_be_planned_are_refused(
    terms: str, settings: TermSettings, levels: tuple[float, ...], needle: str
) -> None:
    with pytest.raises(Exception, match=needle) as info:
        term_plan_options(terms, settings, "n.json", levels)
    assert isinstance(info.value, InputError) or "unknown term" in needle


def test_a_leg_no_order_can_turn_is_refused_by_name(backlash: tuple[PlanContext, Plan]) -> None:
    context, plan = backlash
    tc = context.terms
    assert tc is not None and plan.terms is not None
    legs = tc.legs.copy()
    legs[:, 4] = tc.home[4] + 0.01  # leg 5 commanded to one length: always outward from home
    still = dataclasses.replace(tc, legs=legs)
    rng = np.random.default_rng(2)
    random = (context.candidates.uniform, 10, np.random.default_rng(3))
    with pytest.raises(IdentifiabilityError, match=r"leg\(s\) 5 approached from one side"):
        plan_terms(
            ups_space(context.space), context.validation, plan.terms.options, still,
            plan.exchange.indices, random, rng,
        )  # fmt: skip
