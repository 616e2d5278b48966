"""Calibration pose planning: which poses, how many, and what they buy.

    context = planning_context(design, PlanOptions(...))   # candidates, validation poses
    plan = plan_poses(context, 30)                         # exchange, figures, random sets
    report = evaluate_poses(context, poses, "cal.csv")     # an existing set, O1-O5

Random streams (all from `PlanOptions.seed`, each its own SeedSequence([seed, stream,
size]) so a size's result does not depend on the other sizes asked for): candidates,
the validation poses of the A-criterion, the validation poses of the report (a separate
draw, so the A-optimal plan is not scored on the poses it was optimised for), the
exchange's random starts, and the random comparison sets.

The A-criterion (`criterion="a"`): the mean over the criterion's validation poses of
`trace(W S_v Sigma_z S_v^T W)`, with W = diag(1, 1, 1, rho, rho, rho) and rho the
platform size (calib.planning.information.rotation_scale): orientation errors count as the
displacement they cause at the platform joints. It is `trace(A F^-1)` with
`A = Q^T Q`, Q (p, p) the R factor of the stacked weighted sensitivities.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import InputError
from calib.estimation.methods import ASSUMED_NOISE
from calib.mechanism.design import Design, as_model, check_model
from calib.mechanism.frames import Frames, check_frame
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.terms import Covariates
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.observations.tracker import check_tracker
from calib.planning.candidates import (
    CandidateLimits,
    Candidates,
    Machine,
    PoseBox,
    PoseSet,
    feasible,
    in_box,
    machine_home,
    sample_box,
    sample_candidates,
)
from calib.planning.chain_information import planned_chain_space
from calib.planning.exchange import (
    CRITERIA,
    Criterion,
    ExchangeOptions,
    ExchangeResult,
    exchange_design,
)
from calib.planning.figures import (
    PlanFigures,
    RandomComparison,
    Validation,
    covariances,
    figures_batch,
    figures_of,
    random_comparison,
    validation_grams,
)
from calib.planning.information import (
    Space,
    information_blocks,
    information_space,
    point_information_space,
    pose_sensitivity,
    rotation_scale,
    ups_space,
)
from calib.planning.observability import (
    ObservabilityIndices,
    WeakDirection,
    observability,
    weakest_directions,
)
from calib.planning.term_plan import EvaluatedTerms, PlannedTerms, evaluate_terms, plan_terms
from calib.planning.terms import TermCandidates, TermPlanOptions, term_candidates
from calib.statistics.rank import check_rank

Array = NDArray[np.float64]
CHAIN_MODELS = (54, 60, 66)  # PUS 54, 60; RSS 66 (calib.estimation.chain_procedure)
_CANDIDATES, _CRITERION_POSES, _REPORT_POSES, _EXCHANGE, _RANDOM, _ORDER = range(6)


def _count(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{name}: expected a whole number >= 1, got {value!r}")


@dataclass(frozen=True)
class PlanOptions:
    """What to plan for.

    Attributes:
        box: the pose box about home. limits: stroke margin and conditioning limit.
        noise: the measurement noise weighted by: PoseNoise, or PointNoise for points.
        model: 36, 42 or 48; a chain machine's 54, 60 (PUS) or 66 (RSS).
        frame: "base" or "tracker" (frames identified too).
        tracker: "pose" (a 6-DOF pose tracker) or "points" (targets measured as points).
        criterion: "d" (parameters) or "a" (predicted pose error).
        candidates: candidate poses drawn from the box.
        validation: poses of each validation set (criterion, report).
        random_sets: random pose sets compared with per size.
        exchange: restarts and passes of the exchange.
        seed: the seed of every random stream (module docstring).
        terms: the non-geometric terms covered (calib.planning.terms; pose tracker only).
    """

    box: PoseBox = field(default_factory=PoseBox)
    limits: CandidateLimits = field(default_factory=CandidateLimits)
    noise: PoseNoise | PointNoise = ASSUMED_NOISE
    model: int = 36
    frame: str = "base"
    tracker: str = "pose"
    criterion: Criterion = "d"
    candidates: int = 2000
    validation: int = 200
    random_sets: int = 200
    exchange: ExchangeOptions = field(default_factory=ExchangeOptions)
    seed: int = 0
    terms: TermPlanOptions = field(default_factory=TermPlanOptions)

    def __post_init__(self) -> None:
        if self.model not in CHAIN_MODELS:
            check_model(self.model)
        check_frame(self.frame)
        check_tracker(self.tracker)
        kind = PointNoise if self.tracker == "points" else PoseNoise
        if not isinstance(self.noise, kind):
            raise InputError(f"noise: a {self.tracker} tracker needs a {kind.__name__}")
        if self.criterion not in CRITERIA:
            raise InputError(f"criterion: expected 'd' or 'a', got {self.criterion!r}")
        for name in ("candidates", "validation", "random_sets"):
            _count(name, getattr(self, name))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"seed: expected a whole number >= 0, got {self.seed!r}")
        if self.terms.terms and self.tracker != "pose":
            raise InputError("--terms: a pose tracker only (point data do not take terms yet)")


def stream(seed: int, which: int, size: int = 0) -> np.random.Generator:
    """The generator of one random stream (module docstring)."""
    return np.random.default_rng(np.random.SeedSequence([seed, which, size]))


@dataclass(frozen=True, eq=False)
class PlanContext:
    """What every plan and evaluation of one design and options shares.

    Attributes:
        options: the options. space: the information space.
        home: home position (3,) [m] and rotation (3, 3).
        candidates: the candidate poses (n); random sets come from the uniform ones.
        blocks: their (n, r, p) information blocks.
        weight: (p, p) Q of the A-criterion. validation: the report's validation Grams.
        terms: the candidates extended by the terms' known columns (options.terms), else None.
    """

    options: PlanOptions
    space: Space
    home: tuple[Array, Array]
    candidates: Candidates
    blocks: Array
    weight: Array
    validation: Validation
    terms: TermCandidates | None = None


def planning_context(
    design: Machine,
    options: PlanOptions,
    frames: Frames | None = None,
    targets: ArrayLike | None = None,
) -> PlanContext:
    """Draw the candidates and validation poses and compute their blocks and sensitivities.

    `frames` (pose tracker in its own frame) replaces the assumed tracker placement, e.g.
    by frames registered from measurements. `targets` (m, 3) [m]: a point tracker's
    nominal targets (platform frame), required with `tracker="points"`. `design` a
    chain set (calib.mechanism.chains, its model the options') plans a PUS or RSS
    machine through the chain observation model (calib.planning.chain_information).
    """
    o = options
    space = _space(design, o, frames, targets)
    home = machine_home(design)
    seed = o.seed
    candidates = sample_candidates(
        design, o.box, o.limits, o.candidates, stream(seed, _CANDIDATES), home
    )
    blocks = information_blocks(space, candidates.poses)
    crit = sample_box(design, o.box, o.limits, o.validation, stream(seed, _CRITERION_POSES), home)
    S = pose_sensitivity(space, crit)
    S[:, 3:] *= rotation_scale(design)
    weight = np.asarray(np.linalg.qr(S.reshape(-1, space.size), mode="r"), dtype=float)
    weight /= np.sqrt(len(crit))
    report = sample_box(design, o.box, o.limits, o.validation, stream(seed, _REPORT_POSES), home)
    validation = validation_grams(pose_sensitivity(space, report))
    terms = None
    if o.terms.terms:
        terms = term_candidates(ups_space(space), candidates.poses, blocks, home, o.terms)
    return PlanContext(o, space, home, candidates, blocks, weight, validation, terms)


def _space(
    design: Machine, o: PlanOptions, frames: Frames | None, targets: ArrayLike | None
) -> Space:
    # PlanOptions checked that the noise's type is the tracker's.
    if not isinstance(design, Design):
        return planned_chain_space(design, o.noise, o.model, o.terms.terms, o.frame, frames)
    model = as_model(o.model)
    if isinstance(o.noise, PointNoise):
        if targets is None:
            raise InputError("tracker points: the nominal targets are needed (geometry 'targets')")
        return point_information_space(design, targets, o.noise, model, o.frame)
    return information_space(design, o.noise, model, o.frame, frames)


def _check_identifiable(space: Space, blocks: Array, where: str) -> None:
    """IdentifiabilityError naming the lost directions when the blocks are rank deficient."""
    basis = space.basis if space.reduced else None
    check_rank(blocks.reshape(-1, space.size), space.names, where, basis)


def _figures(context: PlanContext, blocks: Array) -> tuple[PlanFigures, Array]:
    """The figures and Sigma_z (p, p) of one pose set's blocks (K, r, p)."""
    flat = blocks.reshape(-1, blocks.shape[2])
    cov = covariances((flat.T @ flat)[None])
    return figures_of(figures_batch(context.space, cov, context.validation)[0]), cov[0]


def check_plan_size(context: PlanContext, size: int) -> None:
    """Raise InputError unless `size` poses can be planned and compared with random sets.

    Each pose gives r residuals (6, or 3 per point target), so at least ceil(p / r)
    poses, p counting the term coefficients planned for; random sets are drawn from the
    uniform candidates, so at most that many.
    """
    _count("poses", size)
    p, r = context.space.size + context.options.terms.size, context.space.rows
    if r * size < p:
        raise InputError(
            f"poses: {size} poses give {r * size} residuals for {p} parameters; "
            f"plan at least {-(-p // r)} poses"
        )
    pool = context.candidates.uniform
    if size > pool:
        raise InputError(
            f"poses: {size} exceed the {pool} uniform candidates random sets are drawn from; "
            "raise --candidates"
        )


def compare_random(context: PlanContext, size: int) -> RandomComparison:
    """Figures of `options.random_sets` random sets of `size` uniform candidates."""
    check_plan_size(context, size)
    o = context.options
    return random_comparison(
        context.space,
        context.blocks[: context.candidates.uniform],
        context.validation,
        size,
        o.random_sets,
        stream(o.seed, _RANDOM, size),
    )


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned pose set.

    Attributes:
        size: K. poses: the K planned poses (base frame).
        exchange: the exchange's result (candidate indices, criterion, trace per iteration).
        figures: what the plan buys. random: random sets of the same size, same box.
        terms: the term part (row order, directions, payloads, term stds), else None;
            the figures then cover the terms (calib.planning.term_plan).
    """

    size: int
    poses: PoseSet
    exchange: ExchangeResult
    figures: PlanFigures
    random: RandomComparison
    terms: PlannedTerms | None = None


def plan_poses(context: PlanContext, size: int) -> Plan:
    """Plan `size` poses out of the candidates by the options' criterion (module docstring)."""
    check_plan_size(context, size)
    o = context.options
    tc = context.terms
    blocks = context.blocks if tc is None else tc.blocks
    weight = context.weight
    if tc is not None:  # the coefficients' columns carry no weight in the pose error
        weight = np.pad(weight, ((0, 0), (0, blocks.shape[2] - weight.shape[1])))
    result = exchange_design(
        blocks,
        size,
        o.criterion,
        stream(o.seed, _EXCHANGE, size),
        o.exchange,
        weight if o.criterion == "a" else None,
    )
    if tc is not None:
        random_part = (context.candidates.uniform, o.random_sets, stream(o.seed, _RANDOM, size))
        terms, row, random, chosen_poses = plan_terms(
            ups_space(context.space),
            context.validation,
            o.terms,
            tc,
            result.indices,
            random_part,
            stream(o.seed, _ORDER, size),
        )
        poses = context.candidates.poses.subset(chosen_poses)
        return Plan(size, poses, result, figures_of(row), random, terms)
    chosen = context.blocks[result.indices]
    _check_identifiable(context.space, chosen, f"planned {size} poses")
    figures, _ = _figures(context, chosen)
    random = compare_random(context, size)
    return Plan(size, context.candidates.poses.subset(result.indices), result, figures, random)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """An existing pose set scored like a plan.

    Attributes:
        size: n poses. figures: what it buys. random: random sets of n from the box.
        observability: O1-O5 and the condition number of its whitened Jacobian.
        weakest: its weakest parameter directions (theta), largest std first.
        outside_box: poses outside the box. infeasible: poses outside the stroke less
            its margin or above the conditioning limit.
        terms: the term part (options.terms), else None; the figures then cover the terms.
    """

    size: int
    figures: PlanFigures
    random: RandomComparison | None
    observability: ObservabilityIndices
    weakest: tuple[WeakDirection, ...]
    outside_box: int
    infeasible: int
    terms: EvaluatedTerms | None = None


def evaluate_poses(
    context: PlanContext,
    poses: PoseSet,
    source: str,
    weakest: int = 3,
    recorded: tuple[Array, Covariates | None] | None = None,
) -> Evaluation:
    """Score the pose set `poses` (base frame) from `source` against the context's box.

    The random comparison is omitted when the set is larger than the candidate pool.
    Raises IdentifiabilityError naming the lost directions when the set is singular.
    With terms, `recorded` gives the set's encoders (n, 6) [m] and term columns
    (calib.planning.term_plan.evaluate_terms; None: the nominal IK, no columns).
    """
    space = context.space
    blocks = information_blocks(space, poses)
    _check_identifiable(space, blocks, source)
    o = context.options
    fits = len(poses) <= context.candidates.uniform
    part = None
    if context.terms is None:
        figures, cov = _figures(context, blocks)
        random = compare_random(context, len(poses)) if fits else None
    else:
        if recorded is None:
            recorded = (
                inverse_kinematics(ups_space(space).design, poses.positions, poses.rotations),
                None,
            )
        draws = (context.candidates.uniform, o.random_sets, stream(o.seed, _RANDOM, len(poses)))
        part, row, random, cov = evaluate_terms(
            ups_space(space), context.validation, o.terms, context.terms, poses, blocks, recorded,
            draws if fits else None, source,
        )  # fmt: skip
        figures = figures_of(row)
    Ut = space.theta_basis
    theta_cov = Ut @ cov[: space.size, : space.size] @ Ut.T
    return Evaluation(
        size=len(poses),
        figures=figures,
        random=random,
        observability=observability(blocks.reshape(-1, space.size), len(poses)),
        weakest=weakest_directions(theta_cov, space.names[: space.model], weakest),
        outside_box=int(np.sum(~in_box(context.home, o.box, poses))),
        infeasible=int(np.sum(~feasible(space.design, poses, o.limits))),
        terms=part,
    )
