"""The row order of a plan with backlash: each pose's approach directions from its order.

A machine moved from row to row in file order (the first row from home) approaches
leg i of row j from the side of the previous row's command: `d_ij = sign(q_ij - q_i,j-1)`
(+1 outward). The order therefore decides the backlash columns `L_j^-1 e_i d_ij` of the
information (calib.planning.terms.with_backlash), and is chosen to

1. give every leg both directions (else its h_i is the leg offset: not identifiable);
2. keep every leg's move between consecutive rows at least `min_move` (a shorter move may
   not take up the lost motion, so the direction would not be the planned one);
3. maximise log det of the extended information, i.e. (the poses fixed) of the Schur
   complement `S(d) = D(d) - X(d)^T A^-1 X(d)` of the six backlash coefficients, with A
   the information of the other unknowns, `X = sum_j B_j^T L_j^-1 diag(d_j)` and
   `D_il = sum_j d_ji d_jl (L_j^-T L_j^-1)_il`: O(K p) per order instead of O(K p^2).

in that order of priority (a tuple compared lexicographically). Search: random swaps of
two rows of the same group (payload level: rows of one level stay together, the levels
ascending), a swap kept when it improves the score, from the given order and from
random orders within the groups; the best order of all starts wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.planning.terms import move_directions

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
Score = tuple[int, int, float]
# Swap proposals per start and pose: 60 K proposals try each pair of rows of a 30-pose
# plan about four times; 0.2 s for 30 poses, a fifth of the exchange's time
# (benchmarks/bench_plan.py).
_PROPOSALS_PER_POSE = 60


@dataclass(frozen=True, eq=False)
class Ordering:
    """The chosen row order of K planned poses.

    Attributes:
        order: (K,) the poses' indices in row order.
        directions: (K, 6) d_ij of the rows in that order (+1 outward, -1 inward).
        one_sided: legs (1-based) with one direction only (empty for a usable plan).
        short_moves: leg moves shorter than min_move between consecutive rows.
        logdet: log det of the backlash coefficients' Schur complement (-inf: singular).
    """

    order: IntArray
    directions: Array
    one_sided: tuple[int, ...]
    short_moves: int
    logdet: float


class _Scorer:
    """The score (module docstring) of a row order of fixed poses."""

    def __init__(
        self, blocks: Array, whitening: Array, legs: Array, home: Array, min_move: float
    ) -> None:
        q = blocks.shape[2]
        flat = blocks.reshape(-1, q)
        L = np.linalg.cholesky(flat.T @ flat)
        V = np.swapaxes(blocks, 1, 2) @ whitening  # (K, q, 6): B_j^T L_j^-1
        self.Vt = np.linalg.solve(L[None], V)  # A^-1/2 V_j
        self.G = np.swapaxes(whitening, 1, 2) @ whitening  # (K, 6, 6)
        self.legs, self.home, self.min_move = legs, home, min_move

    def directions(self, order: IntArray) -> tuple[Array, int]:
        d, step = move_directions(self.legs[order], self.home)
        return d, int(np.sum(step < self.min_move))

    def score(self, order: IntArray) -> tuple[Score, Array]:
        d, short = self.directions(order)
        one_sided = int(np.sum(~(np.any(d > 0, axis=0) & np.any(d < 0, axis=0))))
        X = np.einsum("ji,jqi->qi", d, self.Vt[order])
        D = np.einsum("ji,jl,jil->il", d, d, self.G[order])
        sign, logdet = np.linalg.slogdet(D - X.T @ X)
        value = float(logdet) if sign > 0 else -np.inf
        return (one_sided, short, -value), d


def _random_order(groups: IntArray, rng: np.random.Generator) -> IntArray:
    """Rows grouped by ascending group, shuffled within each group."""
    parts = [rng.permutation(np.flatnonzero(groups == g)) for g in np.unique(groups)]
    return np.concatenate(parts).astype(np.intp)


def _climb(
    scorer: _Scorer, order: IntArray, groups: IntArray, rng: np.random.Generator
) -> tuple[Score, IntArray]:
    """Random same-group swaps from `order`, each kept when it improves the score."""
    best, _ = scorer.score(order)
    K = order.size
    for _ in range(_PROPOSALS_PER_POSE * K):
        a, b = rng.integers(0, K, size=2)
        if a == b or groups[order[a]] != groups[order[b]]:
            continue
        trial = order.copy()
        trial[a], trial[b] = trial[b], trial[a]
        value, _ = scorer.score(trial)
        if value < best:
            best, order = value, trial
    return best, order


def order_poses(
    blocks: Array,
    whitening: Array,
    legs: Array,
    home: Array,
    groups: IntArray,
    min_move: float,
    rng: np.random.Generator,
    restarts: int = 4,
) -> Ordering:
    """The row order of K poses (module docstring).

    Args:
        blocks: (K, 6, q) whitened rows of the unknowns other than the backlash (full rank).
        whitening: (K, 6, 6) L_j^-1. legs: (K, 6) nominal leg commands [m]; home (6,).
        groups: (K,) payload level index of each pose (rows grouped, ascending).
        min_move: the least leg move between rows [m]. rng: the swaps' and starts' draws.
        restarts: starts: the grouped given order, then random orders within the groups.
    """
    if restarts < 1:
        raise InputError(f"ordering restarts: expected a whole number >= 1, got {restarts}")
    scorer = _Scorer(blocks, whitening, legs, home, min_move)
    start = np.argsort(groups, kind="stable").astype(np.intp)
    best = _climb(scorer, start, groups, rng)
    for _ in range(1, restarts):
        found = _climb(scorer, _random_order(groups, rng), groups, rng)
        if found[0] < best[0]:
            best = found
    (_, short, neg), order = best
    d, _ = scorer.directions(order)
    sided = tuple(
        i + 1 for i in range(d.shape[1]) if not (np.any(d[:, i] > 0) and np.any(d[:, i] < 0))
    )
    return Ordering(order, d, sided, short, -neg)
