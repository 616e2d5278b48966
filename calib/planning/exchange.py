"""Exact optimal designs by exchange: K poses out of n candidates, rank-6 updates.

Each pose contributes a block of r whitened residual rows B_c (r, p) to the information
`M = delta I + sum_{c in design} B_c^T B_c` (p, p). Criteria (both: smaller is better):

    d: D-optimality, maximise log det M; reported as det(M)^(-1/(2p)), the geometric mean
       of the std of the p coordinates along the principal axes [SI, m for joints].
    a: A-optimality of a linear function of the parameters (L-optimality): minimise
       trace(A M^-1) with A = Q^T Q (p, p); reported as sqrt(trace(A M^-1)).

Algorithm: the modified Fedorov exchange (Cook and Nachtsheim 1980, Technometrics 22(3)):
visit each design point in turn, take it out, put in the candidate that improves the
criterion most (possibly the point itself), until a whole pass changes nothing. Restart
0 starts from the greedy sequential design, the others from random K-subsets; the best
result wins. Nothing is recomputed per candidate: the algorithm keeps M^-1 and, for every
candidate, `G_c = B_c M^-1 B_c^T` (r, r) (and for `a`, `H_c = B_c M^-1 A M^-1 B_c^T`), and
changes them by the Woodbury identity when one block enters or leaves (sign s = +1 / -1):

    X = M^-1 b^T (p, r),  D = I + s b X,  M'^-1 = M^-1 - s X D^-1 X^T
    det M' = det M det D                        (matrix determinant lemma)
    G'_c = G_c - s Y_c D^-1 Y_c^T,  Y_c = B_c X (one (rn, p) @ (p, r) product for all c)

so adding candidate c changes log det M by log det(I + G_c) and trace(A M^-1) by
-trace((I + G_c)^-1 H_c). A pose tracker has r = 6 (rank-6 updates), a point tracker
r = 3 per target. Round-off drift is cleared by recomputing the state
from the chosen blocks after every pass.

`delta` (a tiny ridge) keeps M invertible while a start design is singular; see
`ExchangeOptions.regularisation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError
from calib.statistics.batched_spd import spd_logdet, spd_trace_solve, to_last

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]
Criterion = Literal["d", "a"]
CRITERIA: tuple[str, ...] = ("d", "a")
# An exchange is taken when it improves log det by more than this (a relative change of
# det M of 1e-9), or trace(A M^-1) by more than this fraction: far above the round-off of
# the updates (~1e-13 relative), far below any improvement worth a pose.
_IMPROVEMENT = 1e-9


@dataclass(frozen=True)
class ExchangeOptions:
    """Settings of the exchange.

    Attributes:
        restarts: number of starts (>= 1): the greedy design, then random subsets.
        max_passes: passes over the design per start before giving up (>= 1).
        regularisation: delta as a fraction of one average candidate's information per
            coordinate (trace(B^T B) / p). At 1e-8 it changes the log det of any design
            whose smallest eigenvalue exceeds 1e-4 of that average by < 1e-4 p / K, and
            the figures of the result are recomputed without it.
    """

    restarts: int = 4
    max_passes: int = 50
    regularisation: float = 1e-8

    def __post_init__(self) -> None:
        for name in ("restarts", "max_passes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"exchange {name}: expected a whole number >= 1, got {v!r}")
        r = self.regularisation
        if isinstance(r, bool) or not isinstance(r, int | float) or not 0 < r < 1:
            raise InputError(f"exchange regularisation: expected 0 < r < 1, got {r!r}")


@dataclass(frozen=True)
class ExchangeRecord:
    """The criterion after one exchange iteration (one pass over the design points).

    Attributes:
        restart: which start (0: greedy).
        iteration: 0 for the start design, k after pass k.
        criterion: the reported criterion (module docstring; with the ridge delta) [SI].
        exchanges: design points replaced in this pass (0 for the start design).
    """

    restart: int
    iteration: int
    criterion: float
    exchanges: int


@dataclass(frozen=True, eq=False)
class ExchangeResult:
    """The best design found.

    Attributes:
        indices: (K,) candidate indices, ascending.
        criterion: its reported criterion without the ridge [SI].
        trace: every start's records, in order.
        best_restart: the start that found it.
    """

    indices: IntArray
    criterion: float
    trace: tuple[ExchangeRecord, ...]
    best_restart: int


def _check(blocks: Array, size: int, criterion: str, weight: Array | None) -> None:
    if blocks.ndim != 3 or blocks.shape[1] < 1:
        raise InputError(f"blocks: expected shape (n, r, p), got {blocks.shape}")
    n, r, p = blocks.shape
    if criterion not in CRITERIA:
        raise InputError(f"criterion: expected 'd' or 'a', got {criterion!r}")
    if criterion == "a" and (weight is None or weight.ndim != 2 or weight.shape[1] != p):
        raise InputError(f"criterion a: needs a weight Q of shape (r, {p})")
    if not r * size >= p:
        raise InputError(
            f"poses: {size} poses give {r * size} residuals for {p} parameters; "
            f"plan at least {math.ceil(p / r)} poses"
        )
    if size > n:
        raise InputError(f"poses: {size} requested, only {n} candidates")


def ridge(blocks: Array, fraction: float) -> float:
    """delta: `fraction` of one average candidate's information per coordinate [SI^-2]."""
    n, _, p = blocks.shape
    return float(fraction * float(np.sum(blocks * blocks)) / (n * p))


def report_criterion(criterion: str, raw: float, p: int) -> float:
    """Raw criterion (log det M, or trace(A M^-1)) -> the reported one (smaller is better)."""
    if criterion == "d":
        return math.exp(-raw / (2 * p))
    return math.sqrt(max(raw, 0.0))


def raw_criterion(
    blocks: Array,
    indices: IntArray,
    criterion: Criterion,
    weight: Array | None = None,
    delta: float = 0.0,
) -> float:
    """log det M ("d") or trace(A M^-1) ("a") of the design `indices`, from scratch.

    Args:
        blocks: (n, r, p) whitened residual rows of the candidates.
        indices: (K,) the design.
        criterion: "d" or "a" (module docstring).
        weight: (r, p) Q of A = Q^T Q, for "a".
        delta: the ridge added to M.
    """
    chosen = blocks[np.asarray(indices, dtype=np.intp)]
    p = blocks.shape[2]
    flat = chosen.reshape(-1, p)
    M = flat.T @ flat + delta * np.eye(p)
    L = np.linalg.cholesky(M)
    if criterion == "d":
        return 2.0 * float(np.sum(np.log(np.diag(L))))
    if weight is None:
        raise InputError("criterion a: needs the weight Q")
    Z = np.linalg.solve(L, weight.T)  # trace(Q M^-1 Q^T) = |L^-1 Q^T|_F^2
    return float(np.sum(Z * Z))


def criterion_value(
    blocks: Array,
    indices: IntArray,
    criterion: Criterion,
    weight: Array | None = None,
    delta: float = 0.0,
) -> float:
    """The reported criterion (smaller is better, SI) of `indices`; see raw_criterion."""
    raw = raw_criterion(blocks, indices, criterion, weight, delta)
    return report_criterion(criterion, raw, blocks.shape[2])


class ExchangeState:
    """M^-1 and the per-candidate G_c (and H_c) of one design, kept by Woodbury updates.

    Mutable working state of `exchange_design` (public for tests and benchmarks):
    `change` adds and removes blocks, `gains` scores adding each candidate, `refresh`
    recomputes everything from scratch.

    For criterion "a", `H_c = B_c M^-1 A M^-1 B_c^T` (r, r), so the gain of adding c is
    trace((I + G_c)^-1 H_c) without any (r, p) per-candidate product.
    """

    def __init__(
        self, blocks: Array, criterion: str, weight: Array | None, delta: float, design: IntArray
    ) -> None:
        self.blocks = blocks
        self.flat = blocks.reshape(-1, blocks.shape[2])
        self.criterion = criterion
        self.A = None if weight is None else weight.T @ weight
        self.weight = weight
        self.delta = delta
        self.member = np.zeros(blocks.shape[0], dtype=bool)
        self.refresh(design)

    def refresh(self, design: IntArray) -> None:
        """Recompute everything from the blocks of `design` (clears round-off drift)."""
        p = self.blocks.shape[2]
        self.member[:] = False
        self.member[design] = True
        chosen = self.blocks[design].reshape(-1, p)
        M = chosen.T @ chosen + self.delta * np.eye(p)
        L = np.linalg.cholesky(M)
        Linv = np.linalg.solve(L, np.eye(p))
        self.Minv: Array = Linv.T @ Linv
        self.logdet = 2.0 * float(np.sum(np.log(np.diag(L))))
        Z = (self.flat @ self.Minv).reshape(self.blocks.shape)
        self.G: Array = Z @ np.swapaxes(self.blocks, 1, 2)
        if self.weight is not None:
            ZQ = Z @ self.weight.T
            self.H: Array = ZQ @ np.swapaxes(ZQ, 1, 2)
            QL = self.weight @ Linv.T
            self.trace = float(np.sum(QL * QL))

    @property
    def raw(self) -> float:
        return self.logdet if self.criterion == "d" else self.trace

    def change(self, add: list[int], remove: list[int]) -> None:
        """M <- M + sum_add B^T B - sum_remove B^T B as one Woodbury update.

        With V the stacked blocks (rm, p) and signs S = diag(+-1): M'^-1 = M^-1 -
        X K^-1 X^T with X = M^-1 V^T, K = S + V X; det M' = det M det(I + S V X) =
        det M |det K| (|det S| = 1, and both determinants are positive).
        """
        rows = add + remove
        if not rows:
            return
        n, r, p = self.blocks.shape
        V = self.blocks[rows].reshape(-1, p)
        signs = np.repeat([1.0] * len(add) + [-1.0] * len(remove), r)
        X = self.Minv @ V.T  # (p, rm)
        K = np.diag(signs) + V @ X
        Kinv = np.linalg.inv(K)
        Y = (self.flat @ X).reshape(n, r, -1)  # Y_c = B_c M^-1 V^T
        YK = (Y.reshape(-1, Y.shape[2]) @ Kinv).reshape(Y.shape)
        self.G -= YK @ np.swapaxes(Y, 1, 2)
        if self.A is not None:
            AX = self.A @ X
            C = (self.flat @ (self.Minv @ AX)).reshape(Y.shape)  # B_c M^-1 A M^-1 V^T
            N = X.T @ AX
            T = YK @ np.swapaxes(C, 1, 2)
            self.H -= T + np.swapaxes(T, 1, 2)
            self.H += (YK.reshape(-1, YK.shape[2]) @ N).reshape(YK.shape) @ np.swapaxes(YK, 1, 2)
            self.trace -= float(np.sum(Kinv * N))
        self.Minv -= X @ Kinv @ X.T
        self.logdet += float(np.linalg.slogdet(K)[1])
        self.member[add] = True
        self.member[remove] = False

    def gains(self) -> Array:
        """(n,) improvement of the raw criterion when each candidate is added (> 0 better).

        A gain that round-off made non-finite counts as no gain (-inf), never as the best.
        """
        I_G = to_last(self.G)
        for j in range(I_G.shape[0]):
            I_G[j, j] += 1.0
        d = self.criterion == "d"
        out = spd_logdet(I_G) if d else spd_trace_solve(I_G, to_last(self.H))
        out[~np.isfinite(out)] = -np.inf
        return out


def greedy_design(state: ExchangeState, size: int) -> IntArray:
    """Sequential design: add the best candidate to `state` (empty: the ridge) `size` times.

    While the chosen rows cannot yet determine the p coordinates (and a little beyond),
    M is the ridge in some directions and M^-1 ~ 1/delta there: a Woodbury update then
    cancels terms 1/delta apart and its error grows from step to step, so the state is
    recomputed after each of these first additions instead.
    """
    _, r, p = state.blocks.shape
    chosen: list[int] = []
    for _ in range(size):
        g = state.gains()
        g[state.member] = -np.inf
        c = int(np.argmax(g))
        chosen.append(c)
        if r * len(chosen) <= 2 * p:
            state.refresh(np.array(chosen, dtype=np.intp))
        else:
            state.change([c], [])
    design = np.array(chosen, dtype=np.intp)
    state.refresh(design)
    return design


def _tolerance(state: ExchangeState) -> float:
    return _IMPROVEMENT if state.criterion == "d" else _IMPROVEMENT * abs(state.trace)


def _pass(state: ExchangeState, design: IntArray) -> int:
    """One modified-Fedorov pass over the design points (in place); returns the exchanges.

    Step k takes design point k out and puts the best candidate in; the insertion and
    the next step's removal are one rank-2r update (12 for a pose tracker).
    """
    exchanges = 0
    state.change([], [int(design[0])])
    for k in range(design.size):
        i = int(design[k])
        g = state.gains()
        g[state.member] = -np.inf
        c = int(np.argmax(g))
        if not g[c] > g[i] + _tolerance(state):
            c = i
        state.change([c], [int(design[k + 1])] if k + 1 < design.size else [])
        if c != i:
            design[k] = c
            exchanges += 1
    state.refresh(design)
    return exchanges


def exchange_design(
    blocks: Array,
    size: int,
    criterion: Criterion,
    rng: np.random.Generator,
    options: ExchangeOptions | None = None,
    weight: Array | None = None,
) -> ExchangeResult:
    """The best `size`-point design out of the candidates' blocks (module docstring).

    Args:
        blocks: (n, r, p) whitened residual rows of each candidate pose.
        size: K, the number of poses.
        criterion: "d" or "a".
        rng: draws the random start designs (restarts 1.., each `size` of n without
            replacement).
        options: restarts, passes, ridge.
        weight: (r, p) Q with A = Q^T Q, for "a".
    """
    opts = options or ExchangeOptions()
    _check(blocks, size, criterion, weight)
    n, _, p = blocks.shape
    delta = ridge(blocks, opts.regularisation)
    records: list[ExchangeRecord] = []
    starts: list[tuple[float, IntArray, int]] = []
    for restart in range(opts.restarts):
        if restart == 0:
            state = ExchangeState(blocks, criterion, weight, delta, np.zeros(0, dtype=np.intp))
            design = greedy_design(state, size)
        else:
            design = rng.choice(n, size, replace=False).astype(np.intp)
            state = ExchangeState(blocks, criterion, weight, delta, design)
        records.append(ExchangeRecord(restart, 0, report_criterion(criterion, state.raw, p), 0))
        for it in range(1, opts.max_passes + 1):
            swaps = _pass(state, design)
            records.append(
                ExchangeRecord(restart, it, report_criterion(criterion, state.raw, p), swaps)
            )
            if swaps == 0:
                break
        starts.append((report_criterion(criterion, state.raw, p), np.sort(design), restart))
    # The first of the best (ExchangeOptions keeps restarts >= 1).
    _, indices, which = min(starts, key=lambda start: start[0])
    final = criterion_value(blocks, indices, criterion, weight)
    return ExchangeResult(indices, final, tuple(records), which)
