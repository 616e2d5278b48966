"""Speed of pose planning (calib.planning) beside a naive greedy recomputation, same run.

    python benchmarks/bench_plan.py [--poses 30] [--candidates 2000] [--repeat 3] [--seed 0]

Then: planning with the non-geometric terms (backlash, compliance at payload levels 0,
0.5, 1 of a 200 kg load) beside the same plan without them, and the row order's search.
Last: the whole plan (candidates to figures) of the PUS (54) and RSS (66) reference
machines over their default box (calib.planning.chain_information) beside the UPS one's.

Figures, not tests. Planning K = 30 poses from 2000 candidates (target: <= 5 s on
one core) is timed as the command runs it: candidates and their information blocks,
the exchange (modified Fedorov, rank-6 Woodbury updates, 4 starts), and the comparison
with random sets. The baseline is the naive greedy sequential design: each of the K
steps forms M + B_c^T B_c for every candidate and takes its log det from scratch (one
batched LAPACK call per step, so it is not slowed by Python loops). Our own greedy start
(the same choices by rank-6 updates) is timed beside it; both must pick the same poses.

The matrices are small (36 x 36, 6 x 6), where multi-threaded BLAS only adds overhead
and noise: one thread, by threadpoolctl when installed, else by the environment
variables set before numpy is imported. Run from the repository root.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_HAVE_THREADPOOLCTL = importlib.util.find_spec("threadpoolctl") is not None
if not _HAVE_THREADPOOLCTL:
    for _var in _THREAD_VARS:
        os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.mechanism.chains.pus import PusChains  # noqa: E402
from calib.mechanism.chains.pus_design import default_pus_design  # noqa: E402
from calib.mechanism.chains.rss import RssChains  # noqa: E402
from calib.mechanism.chains.rss_design import rss_design  # noqa: E402
from calib.mechanism.design import default_design  # noqa: E402
from calib.planning.candidates import PoseBox  # noqa: E402
from calib.planning.chain_information import chain_translation  # noqa: E402
from calib.planning.exchange import ExchangeState, exchange_design, greedy_design, ridge  # noqa: E402
from calib.planning.poses import (  # noqa: E402
    PlanOptions,
    compare_random,
    plan_poses,
    planning_context,
    stream,
)
from calib.planning.term_plan import arrange  # noqa: E402
from calib.planning.terms import term_plan_options  # noqa: E402
from tests.terms_data import SETTINGS  # noqa: E402

Array = NDArray[np.float64]
TARGET = 5.0  # [s] K = 30 from 2000 candidates, one core


@contextlib.contextmanager
def one_thread() -> Iterator[str]:
    """Limit BLAS to one thread; yields how."""
    if _HAVE_THREADPOOLCTL:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            yield "threadpoolctl, 1 thread"
    else:
        yield "environment variables, 1 thread"


def best_time(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of `repeat` calls [s] (best-of filters out the other users' load)."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def naive_greedy(blocks: Array, size: int, delta: float) -> list[int]:
    """Greedy D-optimal design recomputing log det(M + B_c^T B_c) for every candidate."""
    p = blocks.shape[2]
    info = np.swapaxes(blocks, 1, 2) @ blocks  # (n, p, p) per-candidate information
    M = delta * np.eye(p)
    chosen: list[int] = []
    for _ in range(size):
        _, logdet = np.linalg.slogdet(M[None] + info)
        logdet[chosen] = -np.inf
        c = int(np.argmax(logdet))
        chosen.append(c)
        M = M + info[c]
    return chosen


def fast_greedy(blocks: Array, size: int, delta: float) -> list[int]:
    """The same greedy design by the exchange's rank-6 updates (its restart 0)."""
    state = ExchangeState(blocks, "d", None, delta, np.zeros(0, dtype=np.intp))
    return [int(c) for c in greedy_design(state, size)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=30, help="K, poses to plan")
    parser.add_argument("--candidates", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best kept)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    design = default_design()
    options = PlanOptions(box=PoseBox(0.08, 0.2), candidates=args.candidates, seed=args.seed)
    K = args.poses
    with one_thread() as how:
        print(
            f"plan benchmark: default design, K = {K} from {args.candidates} candidates, "
            f"box +-80 mm +-0.2 rad, seed {args.seed}, BLAS {how}; best of {args.repeat}"
        )
        t_context = best_time(lambda: planning_context(design, options), args.repeat)
        context = planning_context(design, options)
        blocks = context.blocks
        delta = ridge(blocks, options.exchange.regularisation)

        def exchange() -> object:
            return exchange_design(blocks, K, "d", stream(args.seed, 3, K), options.exchange)

        t_exchange = best_time(exchange, args.repeat)
        t_random = best_time(lambda: compare_random(context, K), args.repeat)
        t_naive = best_time(lambda: naive_greedy(blocks, K, delta), args.repeat)
        t_fast = best_time(lambda: fast_greedy(blocks, K, delta), args.repeat)
        same = naive_greedy(blocks, K, delta) == fast_greedy(blocks, K, delta)
        terms = term_plan_options("backlash,compliance", SETTINGS, "bench", (0.0, 0.5, 1.0))
        with_terms = planning_context(design, dataclasses.replace(options, terms=terms))
        t_plain_plan = best_time(lambda: plan_poses(context, K), args.repeat)
        t_terms_plan = best_time(lambda: plan_poses(with_terms, K), args.repeat)
        tc, chosen = with_terms.terms, plan_poses(with_terms, K).exchange.indices
        assert tc is not None

        def order() -> object:
            return arrange(tc, chosen, context.space.size, terms, np.random.default_rng(0))

        t_order = best_time(order, args.repeat)
        t_ups = best_time(lambda: plan_poses(planning_context(design, options), K), args.repeat)
        t_chains = {}
        for chains in (PusChains(default_pus_design()), RssChains(rss_design())):
            box = PoseBox(chain_translation(chains), options.box.rotation)
            mine = dataclasses.replace(options, box=box, model=chains.model)

            def whole(c: PusChains | RssChains = chains, o: PlanOptions = mine) -> object:
                return plan_poses(planning_context(c, o), K)

            t_chains[chains.architecture] = best_time(whole, args.repeat)
    total = t_context + t_exchange + t_random
    restarts = options.exchange.restarts
    print(f"{'step':<58} {'time':>9}")
    print(f"{'candidates, blocks, validation poses':<58} {t_context:>8.3f}s")
    print(f"{f'exchange ({restarts} starts: greedy + random)':<58} {t_exchange:>8.3f}s")
    print(f"{f'random comparison ({options.random_sets} sets)':<58} {t_random:>8.3f}s")
    met = "met" if total <= TARGET else "NOT met"
    print(f"{'planning total':<58} {total:>8.3f}s  target <= {TARGET:g} s: {met}")
    print(f"{'greedy start, rank-6 updates (ours)':<58} {t_fast:>8.3f}s")
    print(f"{'greedy start, naive recomputation of every log det':<58} {t_naive:>8.3f}s")
    print(
        f"naive / ours = {t_naive / t_fast:.1f}x for the same greedy design "
        f"({'identical choices' if same else 'DIFFERENT choices'}); the naive greedy alone "
        f"is {t_naive / t_exchange:.2f}x our whole {restarts}-start exchange"
    )
    print(
        f"plan_poses without terms {t_plain_plan:.3f}s; with backlash and compliance at 3 "
        f"payload levels {t_terms_plan:.3f}s ({t_terms_plan / t_plain_plan:.2f}x; the row "
        f"order's search {t_order:.3f}s of it)"
    )
    for kind, t in t_chains.items():
        print(
            f"whole plan, {kind} reference machine: {t:.3f}s, {t / t_ups:.2f}x the UPS "
            f"default design's {t_ups:.3f}s (target <= {TARGET:g} s: "
            f"{'met' if t <= TARGET else 'NOT met'})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
