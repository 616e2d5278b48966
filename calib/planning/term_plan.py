"""A plan's term part: the row order, the payload per row, and what the plan buys.

Given the exchange's extended candidates (calib.planning.terms), the planned poses are
put in row order (grouped by payload level, ascending; with backlash the order of
calib.planning.ordering), and the plan's information is that of the poses in this order:
the compliance columns of each row's payload, the backlash columns of each row's move.
The figures of calib.planning.figures are computed from the geometry's block of the
inverse of this extended information (so they cover the terms), beside each term's rms
coefficient std; random sets of the same size are scored the same way, their rows in the
order drawn (directions from their moves, payload levels as drawn).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError
from calib.mechanism.design import N_LEGS
from calib.mechanism.terms import Covariates, leg_forces, term_parameter_names
from calib.planning.candidates import PoseSet
from calib.planning.figures import (
    RandomComparison,
    Validation,
    covariances,
    figures_batch,
    figures_of,
)
from calib.planning.information import InformationSpace
from calib.planning.ordering import Ordering, order_poses
from calib.planning.terms import (
    TermCandidates,
    TermFigures,
    TermPlanOptions,
    figures_of_terms,
    move_directions,
    term_figures,
    whitening,
    with_backlash,
)
from calib.statistics.rank import check_rank

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class PlannedTerms:
    """The term part of a plan.

    Attributes:
        options: the terms planned for.
        rows: (K,) extended candidate indices in row order.
        directions: (K, 6) each row's planned approach directions (backlash), else None.
        mass: (K,) each row's payload [kg] (payload levels), else None.
        ordering: the backlash ordering's result, else None.
        figures: each term's rms coefficient std of the plan.
        random_median, random_best5: the same for random sets of the same size.
    """

    options: TermPlanOptions
    rows: IntArray
    directions: Array | None
    mass: Array | None
    ordering: Ordering | None
    figures: TermFigures
    random_median: TermFigures
    random_best5: TermFigures


def level_of(tc: TermCandidates, rows: IntArray) -> IntArray:
    """(K,) the payload level index of extended candidates `rows`."""
    n = int(tc.pose.max()) + 1
    out: IntArray = (np.asarray(rows) // n).astype(np.intp)
    return out


def ordered_blocks(
    tc: TermCandidates, rows: IntArray, p: int, options: TermPlanOptions
) -> tuple[Array, Array | None]:
    """Blocks (..., K, 6, p + k) of extended candidates `rows` (..., K) in row order, and
    the directions (..., K, 6) their moves imply (backlash), else None."""
    blocks = tc.blocks[rows]
    if "backlash" not in options.terms:
        return blocks, None
    d, _ = move_directions(tc.legs[rows], tc.home)
    return with_backlash(blocks, tc.whitening[rows], d, p), d


def arrange(
    tc: TermCandidates,
    indices: IntArray,
    p: int,
    options: TermPlanOptions,
    rng: np.random.Generator,
) -> tuple[IntArray, Ordering | None]:
    """The exchange's `indices` in row order (module docstring) and the backlash ordering."""
    groups = level_of(tc, indices)
    if "backlash" not in options.terms:
        return indices[np.argsort(groups, kind="stable")], None
    found = order_poses(
        tc.blocks[indices],
        tc.whitening[indices],
        tc.legs[indices],
        tc.home,
        groups,
        options.min_move,
        rng,
    )
    return indices[found.order], found


def check_terms_identifiable(
    space: InformationSpace, options: TermPlanOptions, blocks: Array, where: str
) -> None:
    """IdentifiabilityError naming the lost directions when the blocks (K, 6, p + k) of
    the geometry (and frames) and the terms are rank deficient."""
    names = space.names + term_parameter_names(options.terms)
    k = options.size
    basis = None
    if space.reduced:
        P, p = space.basis.shape
        basis = np.zeros((P + k, p + k))
        basis[:P, :p] = space.basis
        basis[P:, p:] = np.eye(k)
    check_rank(blocks.reshape(-1, blocks.shape[-1]), names, where, basis)


def set_figures(
    space: InformationSpace,
    validation: Validation,
    options: TermPlanOptions,
    tc: TermCandidates,
    blocks: Array,
) -> tuple[Array, Array, Array]:
    """(s, 6) figures (FIELDS), (s, terms) term std and the covariances (s, p + k, p + k)
    (planner coordinates, scaled terms) of pose sets' blocks (s, K, 6, p + k)."""
    s = blocks.shape[0]
    flat = blocks.reshape(s, -1, blocks.shape[-1])
    cov = covariances(np.swapaxes(flat, 1, 2) @ flat)
    p = space.size
    return (
        figures_batch(space, np.ascontiguousarray(cov[:, :p, :p]), validation),
        term_figures(options.terms, cov[:, p:, p:], tc.scale),
        cov,
    )


def random_term_comparison(
    space: InformationSpace,
    validation: Validation,
    options: TermPlanOptions,
    tc: TermCandidates,
    uniform: int,
    size: int,
    sets: int,
    rng: np.random.Generator,
    chunk: int = 50,
) -> tuple[RandomComparison, TermFigures, TermFigures]:
    """`sets` random `size`-subsets of the uniform candidates at every payload level (each
    by `rng.choice(pool, size, replace=False)`, rows in the order drawn): their figures'
    and term stds' median and 5th percentile (singular sets count as inf)."""
    n = int(tc.pose.max()) + 1
    levels = len(options.levels)
    pool = (np.arange(levels)[:, None] * n + np.arange(uniform)[None]).reshape(-1)
    draws = np.stack([pool[rng.choice(pool.size, size, replace=False)] for _ in range(sets)])
    rows, term_rows = [], []
    for start in range(0, sets, chunk):  # bounded memory: chunk * 6K * (p + k) floats
        blocks, _ = ordered_blocks(tc, draws[start : start + chunk], space.size, options)
        fig, tfig, _ = set_figures(space, validation, options, tc, blocks)
        rows.append(fig)
        term_rows.append(tfig)
    table, terms = np.concatenate(rows), np.concatenate(term_rows)
    with np.errstate(invalid="ignore"):
        median, best5 = np.percentile(table, 50, axis=0), np.percentile(table, 5, axis=0)
        t_median, t_best5 = np.percentile(terms, 50, axis=0), np.percentile(terms, 5, axis=0)
    return (
        RandomComparison(sets, figures_of(median), figures_of(best5)),
        figures_of_terms(options.terms, t_median),
        figures_of_terms(options.terms, t_best5),
    )


def _one_sided(directions: Array, where: str) -> None:
    """IdentifiabilityError naming the legs with one approach direction in (K, 6)
    (calib identify refuses such data, whatever the model)."""
    d = directions
    legs = [
        str(i + 1) for i in range(d.shape[1]) if not (np.any(d[:, i] > 0) and np.any(d[:, i] < 0))
    ]
    if legs:
        raise IdentifiabilityError(
            f"{where}: leg(s) {', '.join(legs)} approached from one side only (--terms "
            "backlash needs both directions on every leg)"
        )


def plan_terms(
    space: InformationSpace,
    validation: Validation,
    options: TermPlanOptions,
    tc: TermCandidates,
    indices: IntArray,
    random: tuple[int, int, np.random.Generator],
    rng: np.random.Generator,
) -> tuple[PlannedTerms, Array, RandomComparison, IntArray]:
    """The plan of the exchange's `indices`: its term part, its (6,) figures, the random
    comparison (`random`: uniform candidates, sets, their generator) and the candidate
    poses in row order; `rng` draws the ordering's swaps."""
    where = f"planned {indices.size} poses"
    known = tuple(t for t in options.terms if t != "backlash")  # the order's fixed part
    check_terms_identifiable(space, replace(options, terms=known), tc.blocks[indices], where)
    rows, ordering = arrange(tc, indices, space.size, options, rng)
    blocks, d = ordered_blocks(tc, rows, space.size, options)
    if d is not None:
        _one_sided(d, f"{where}, in every row order tried")
    check_terms_identifiable(space, options, blocks, where)
    fig, tfig, _ = set_figures(space, validation, options, tc, blocks[None])
    uniform, sets, draws = random
    comparison, median, best5 = random_term_comparison(
        space, validation, options, tc, uniform, rows.size, sets, draws
    )
    mass = None if tc.mass is None or not options.payload_levels else tc.mass[rows]
    figures = figures_of_terms(options.terms, tfig[0])
    part = PlannedTerms(options, rows, d, mass, ordering, figures, median, best5)
    return part, fig[0], comparison, tc.pose[rows]


@dataclass(frozen=True, eq=False)
class EvaluatedTerms:
    """The term part of an evaluated pose set.

    Attributes:
        options: the terms. directions_from: where its approach directions came from.
        figures: each term's rms coefficient std.
        random_median, random_best5: random sets of its size (None without comparison).
    """

    options: TermPlanOptions
    directions_from: str | None
    figures: TermFigures
    random_median: TermFigures | None
    random_best5: TermFigures | None


def evaluate_terms(
    space: InformationSpace,
    validation: Validation,
    options: TermPlanOptions,
    tc: TermCandidates,
    poses: PoseSet,
    blocks: Array,
    recorded: tuple[Array, Covariates | None],
    random: tuple[int, int, np.random.Generator] | None,
    source: str,
) -> tuple[EvaluatedTerms, Array, RandomComparison | None, Array]:
    """An existing set's term part, its (6,) figures, the random comparison and its
    covariance (p + k, p + k) (planner coordinates, SI terms).

    blocks (n, 6, p): its reduced rows. recorded: its encoders (n, 6) [m] and term columns:
    the payload from `mass` (else the nominal's load), the approach directions from
    `dir1..dir6`, else from the encoders' moves in row order (the first from home).
    """
    Linv = whitening(space, poses)
    cov_in = recorded[1]
    ext, origin = blocks, None
    load = options.settings.load
    if "compliance" in options.terms and load is not None:
        mass = cov_in.mass if cov_in is not None and cov_in.mass is not None else None
        mass = np.full(len(poses), load.mass) if mass is None else mass
        f = leg_forces(space.design, poses.positions, poses.rotations, mass, load)
        ext = np.concatenate([ext, Linv * (f * tc.scale[-N_LEGS:])[:, None, :]], axis=2)
    if "backlash" in options.terms:
        if cov_in is not None and cov_in.direction is not None:
            d, origin = cov_in.direction, "its dir1..dir6 columns"
        else:
            d, _ = move_directions(recorded[0], tc.home)
            origin = "its encoders' moves in row order (the first from home)"
        _one_sided(d, source)
        ext = with_backlash(ext, Linv, d, space.size)
    check_terms_identifiable(space, options, ext, source)
    fig, tfig, cov = set_figures(space, validation, options, tc, ext[None])
    comparison, median, best5 = None, None, None
    if random is not None:
        uniform, sets, draws = random
        comparison, median, best5 = random_term_comparison(
            space, validation, options, tc, uniform, len(poses), sets, draws
        )
    unscale = np.concatenate([np.ones(space.size), tc.scale])
    part = EvaluatedTerms(options, origin, figures_of_terms(options.terms, tfig[0]), median, best5)
    return part, fig[0], comparison, cov[0] * np.outer(unscale, unscale)
