"""The exchange algorithm (calib.planning.exchange) and its batched algebra
(calib.statistics.batched_spd).

Updates by Woodbury and the determinant lemma must equal a recomputation from the
chosen blocks to round-off; the exchange must end in a design no single swap improves.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.typing import NDArray

from calib.errors import InputError
from calib.planning.exchange import (
    ExchangeOptions,
    ExchangeRecord,
    ExchangeState,
    exchange_design,
    greedy_design,
    raw_criterion,
    report_criterion,
    ridge,
)
from calib.statistics.batched_spd import spd_logdet, spd_trace_solve, to_last

Array = NDArray[np.float64]
EPS = float(np.finfo(float).eps)


def random_blocks(rng: np.random.Generator, n: int, p: int) -> Array:
    """Candidate blocks (n, 6, p) with unequal column scales, like whitened Jacobians."""
    scales = np.exp(rng.uniform(-2.0, 2.0, p))
    out: Array = rng.normal(size=(n, 6, p)) * scales
    return out


def weight_of(rng: np.random.Generator, p: int) -> Array:
    return np.asarray(np.linalg.qr(rng.normal(size=(3 * p, p)), mode="r"), dtype=np.float64)


def condition(blocks: Array, design: NDArray[np.intp], delta: float) -> float:
    flat = blocks[design].reshape(-1, blocks.shape[2])
    return float(np.linalg.cond(flat.T @ flat + delta * np.eye(blocks.shape[2])))


@pytest.mark.parametrize("criterion", ["d", "a"])
def test_updates_match_recomputation(criterion: str) -> None:
    rng = np.random.default_rng(101)
    n, p, K = 300, 24, 10
    blocks = random_blocks(rng, n, p)
    weight = weight_of(rng, p) if criterion == "a" else None
    delta = ridge(blocks, 1e-8)
    design = rng.choice(n, K, replace=False).astype(np.intp)
    state = ExchangeState(blocks, criterion, weight, delta, design)
    members = list(design)
    steps = 0
    # Single adds and removes (rank 6) and the combined add-and-remove (rank 12).
    for _ in range(12):
        out_c = int(members.pop(int(rng.integers(len(members)))))
        free = np.flatnonzero(~state.member)
        in_c = int(rng.choice(free[free != out_c]))
        if steps % 3 == 0:
            state.change([in_c], [])
            state.change([], [out_c])
            steps += 2
        else:
            state.change([in_c], [out_c])
            steps += 1
        members.append(in_c)
    chosen = np.array(members, dtype=np.intp)
    fresh = ExchangeState(blocks, criterion, weight, delta, chosen)
    # Each update loses about cond(M) eps relative to M^-1; the errors add over the steps.
    tol = 10 * steps * condition(blocks, chosen, delta) * EPS
    assert np.array_equal(state.member, fresh.member)
    np.testing.assert_allclose(state.Minv, fresh.Minv, rtol=0, atol=tol * np.abs(fresh.Minv).max())
    np.testing.assert_allclose(state.G, fresh.G, rtol=0, atol=tol * np.abs(fresh.G).max())
    raw = raw_criterion(blocks, chosen, criterion, weight, delta)  # type: ignore[arg-type]
    assert state.raw == pytest.approx(raw, rel=tol, abs=tol)
    assert fresh.raw == pytest.approx(raw, rel=tol, abs=tol)
    if criterion == "a":
        np.testing.assert_allclose(state.H, fresh.H, rtol=0, atol=tol * np.abs(fresh.H).max())


@pytest.mark.parametrize("criterion", ["d", "a"])
def test_gains_are_the_criterion_change_of_adding_each_candidate(criterion: str) -> None:
    rng = np.random.default_rng(102)
    n, p, K = 120, 18, 6
    blocks = random_blocks(rng, n, p)
    weight = weight_of(rng, p) if criterion == "a" else None
    delta = ridge(blocks, 1e-8)
    design = rng.choice(n, K, replace=False).astype(np.intp)
    state = ExchangeState(blocks, criterion, weight, delta, design)
    gains = state.gains()
    base = raw_criterion(blocks, design, criterion, weight, delta)  # type: ignore[arg-type]
    tol = 100 * p * EPS * abs(base) * condition(blocks, design, delta)
    for c in rng.choice(np.flatnonzero(~state.member), 15, replace=False):
        after = raw_criterion(blocks, np.append(design, c), criterion, weight, delta)  # type: ignore[arg-type]
        change = after - base if criterion == "d" else base - after
        assert gains[c] == pytest.approx(change, abs=tol)
        assert gains[c] > 0  # adding information always helps both criteria


@pytest.mark.parametrize("criterion", ["d", "a"])
def test_no_single_swap_improves_the_exchange_result(criterion: str) -> None:
    rng = np.random.default_rng(103)
    n, p, K = 40, 8, 5
    blocks = random_blocks(rng, n, p)
    weight = weight_of(rng, p) if criterion == "a" else None
    result = exchange_design(blocks, K, criterion, rng, ExchangeOptions(restarts=3), weight)  # type: ignore[arg-type]
    best = raw_criterion(blocks, result.indices, criterion, weight)  # type: ignore[arg-type]
    sign = 1.0 if criterion == "d" else -1.0  # d maximises log det, a minimises the trace
    for k, c in itertools.product(range(K), np.setdiff1d(np.arange(n), result.indices)):
        trial = result.indices.copy()
        trial[k] = c
        value = raw_criterion(blocks, trial, criterion, weight)  # type: ignore[arg-type]
        # The exchange stops only when no swap gains more than 1e-9 (relative for a).
        assert sign * (value - best) <= 1e-9 * max(1.0, abs(best))


def test_exchange_finds_the_optimum_of_a_small_problem() -> None:
    rng = np.random.default_rng(104)
    n, p, K = 12, 6, 3
    blocks = random_blocks(rng, n, p)
    values = {
        s: raw_criterion(blocks, np.array(s, dtype=np.intp), "d")
        for s in itertools.combinations(range(n), K)
    }
    optimum = max(values, key=lambda s: values[s])
    result = exchange_design(blocks, K, "d", rng)
    assert tuple(int(i) for i in result.indices) == optimum
    assert result.criterion == pytest.approx(report_criterion("d", values[optimum], p), rel=1e-12)


def test_trace_records_each_start_and_never_worsens() -> None:
    rng = np.random.default_rng(105)
    blocks = random_blocks(rng, 200, 12)
    opts = ExchangeOptions(restarts=3)
    result = exchange_design(blocks, 6, "d", rng, opts)
    assert all(isinstance(r, ExchangeRecord) for r in result.trace)
    assert sorted({r.restart for r in result.trace}) == [0, 1, 2]
    for restart in range(3):
        rows = [r for r in result.trace if r.restart == restart]
        assert [r.iteration for r in rows] == list(range(len(rows)))
        assert rows[0].exchanges == 0 and rows[-1].exchanges == 0  # start, then converged
        values = [r.criterion for r in rows]
        assert all(b <= a * (1 + 1e-12) for a, b in itertools.pairwise(values))
    best_last = [r for r in result.trace if r.restart == result.best_restart][-1]
    # The trace carries the ridge delta (1e-8 of the mean information): a relative change
    # of the reported det^(-1/2p) of about delta / lambda_min, far below 1e-4 here.
    assert best_last.criterion == pytest.approx(result.criterion, rel=1e-4)


def test_exchange_refuses_bad_requests() -> None:
    rng = np.random.default_rng(106)
    blocks = random_blocks(rng, 20, 12)
    with pytest.raises(InputError, match="plan at least 2 poses"):
        exchange_design(blocks, 1, "d", rng)
    with pytest.raises(InputError, match="only 20 candidates"):
        exchange_design(blocks, 21, "d", rng)
    with pytest.raises(InputError, match="needs a weight"):
        exchange_design(blocks, 4, "a", rng)
    with pytest.raises(InputError, match="criterion"):
        exchange_design(blocks, 4, "e", rng)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="restarts"):
        ExchangeOptions(restarts=0)


def test_batched_logdet_and_trace_solve_match_lapack() -> None:
    rng = np.random.default_rng(107)
    X = rng.normal(size=(500, 6, 9))
    S = np.eye(6) + X @ np.swapaxes(X, 1, 2)
    H = rng.normal(size=(500, 6, 6))
    np.testing.assert_allclose(spd_logdet(to_last(S)), np.linalg.slogdet(S)[1], rtol=1e-12)
    expected = np.trace(np.linalg.solve(S, H), axis1=1, axis2=2)
    got = spd_trace_solve(to_last(S), to_last(H))
    # |trace| can be small against its terms: compare with the scale of S^-1 H.
    scale = np.abs(np.linalg.solve(S, H)).sum(axis=(1, 2))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * scale.max())


def test_greedy_from_the_ridge_matches_the_naive_greedy() -> None:
    # Rows of one block nearly dependent and scales spread over decades, as a point
    # tracker's (three targets of one rigid platform): the early Woodbury updates from
    # M = delta I would lose everything to cancellation without the recomputation.
    rng = np.random.default_rng(108)
    n, r, p = 400, 9, 30
    base = rng.normal(size=(n, 6, p)) * np.exp(rng.uniform(-3.0, 3.0, p))
    mix = rng.normal(size=(n, r, 6))
    blocks = mix @ base + 1e-3 * rng.normal(size=(n, r, p))
    delta = ridge(blocks, 1e-8)
    state = ExchangeState(blocks, "d", None, delta, np.zeros(0, dtype=np.intp))
    design = greedy_design(state, 12)
    chosen: list[int] = []
    for _ in range(12):
        values = np.array(
            [
                raw_criterion(blocks, np.array([*chosen, c], dtype=np.intp), "d", None, delta)
                if c not in chosen
                else -np.inf
                for c in range(n)
            ]
        )
        chosen.append(int(np.argmax(values)))
    assert design.tolist() == chosen
    fresh = ExchangeState(blocks, "d", None, delta, design)
    tol = 10 * 12 * condition(blocks, design, delta) * EPS
    np.testing.assert_allclose(state.G, fresh.G, rtol=0, atol=tol * np.abs(fresh.G).max())
