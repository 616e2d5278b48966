"""The interface every chain kind implements, and what is shared above it.

Six chains close the loops between the base and the platform; chain i reaches its
platform joint a_i (platform frame) through a rod (or leg) from a base-side joint that
the actuator coordinate q_i moves. Poses: p (n, 3) [m], R (n, 3, 3) (platform into base).
Residual of chain i at measurement j (m of rod length; zero on the model):

    UPS  r = L0_i + s_i q_i - |p + R a_i - b_i|
    PUS  r = l_i - |p + R a_i - b_i - s_i q_i e_i|
    RSS  r = l_i - |p + R a_i - c_i(q_i)|

Pose derivative `dr/dx` for the pose increment x = (dp [m], dphi [rad]) in base axes,
R <- exp(dphi) R (the twist of calib.mechanism.ik.inverse_jacobian: dr/dx = -J_x for UPS).
Parameter derivative per chain (n, 6, k) in the chain's own order (`chain_indices`
places it in theta); unit vectors are differentiated in the chart centred at the chain
set itself (calib.mechanism.chains.tangent), so a Gauss-Newton step `delta` is applied
by `with_theta(to_theta() + delta)`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import WorkspaceError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.ik import _poses

if TYPE_CHECKING:
    from calib.mechanism.chains.pus_design import PusDesign
    from calib.mechanism.chains.rss_design import RssDesign

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ChainSet(Protocol):
    """The six chains of one kind, with their parameters (a frozen value)."""

    @property
    def architecture(self) -> str:
        """'UPS', 'PUS' or 'RSS'."""
        ...

    @property
    def design(self) -> Design | PusDesign | RssDesign:
        """The geometry (calib.mechanism.design.Design for UPS)."""
        ...

    @property
    def model(self) -> int:
        """Number of parameters (36/42/48, 54/60, 66)."""
        ...

    @property
    def platform_joints(self) -> Array:
        """a_i (6, 3) [m], platform frame."""
        ...

    @property
    def stroke(self) -> tuple[float, float] | None:
        """Actuator limits (q_min, q_max) [m or rad], or None."""
        ...

    def residuals(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        """Constraint residuals (n, 6) [m] at poses (n, 3), (n, 3, 3), actuators q (n, 6)."""
        ...

    def pose_jacobian(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        """dr/dx (n, 6, 6), x = (dp, dphi) in base axes."""
        ...

    def actuator_derivative(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        """dr_i/dq_i (n, 6) [m/m or m/rad] (how encoder noise enters the residual)."""
        ...

    def parameter_blocks(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        """dr_i/d(chain i's parameters) (n, 6, k), k = model / 6."""
        ...

    def linearisation(
        self, p: ArrayLike, R: ArrayLike, q: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        """(residuals, pose_jacobian, actuator_derivative, parameter_blocks) at once, the
        shared rod state computed once (what identification evaluates per iteration)."""
        ...

    def inverse_kinematics(self, p: ArrayLike, R: ArrayLike, strict: bool = True) -> Array:
        """Actuator coordinates q (n, 6) that close every loop at the poses (assembly rule
        of the kind); WorkspaceError naming the pose index and the leg when unreachable,
        or NaN for those legs when not `strict` (a workspace sampler's filter)."""
        ...

    def base_side_joints(self, q: ArrayLike) -> Array:
        """Where each rod (leg) starts, (n, 6, 3) [m], base frame, at actuators q (n, 6)."""
        ...

    def rod_lengths(self, q: ArrayLike) -> Array:
        """Rod (leg) lengths (n, 6) [m] at actuators q (n, 6)."""
        ...

    def to_theta(self) -> Array:
        """The parameter vector (model,) in DESIGN's order (unit vectors: chart at itself, 0)."""
        ...

    def with_theta(self, theta: ArrayLike) -> ChainSet:
        """A copy at parameters theta (model,), unit vectors in the chart of self."""
        ...

    def parameter_names(self) -> tuple[str, ...]:
        """Names of theta's entries, e.g. 'a1x', 'e3t1', 'l_6'."""
        ...

    def chain_indices(self, leg: int) -> NDArray[np.intp]:
        """Indices into theta (k,) of chain `leg`'s (0-based) parameters, block order."""
        ...


def chain_index_table(chains: ChainSet) -> NDArray[np.intp]:
    """(6, k) theta index of every chain's block column."""
    return np.stack([chains.chain_indices(i) for i in range(N_LEGS)])


def dense_jacobian(chains: ChainSet, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
    """dr/dtheta (n, 6, model) in theta's order, from the per-chain blocks."""
    return placed_blocks(chains, chains.parameter_blocks(p, R, q))


def placed_blocks(chains: ChainSet, blocks: Array, columns: int = 0) -> Array:
    """The blocks (n, 6, k) placed in theta's order: (n, 6, model + columns), the
    `columns` after theta zero."""
    J = np.zeros((blocks.shape[0], N_LEGS, chains.model + columns))
    # Per chain (six copies, not per pose): a run of consecutive columns is a slice
    # (PUS, RSS, UPS's joints), several times faster than a scattered fancy index.
    table = chain_index_table(chains)
    for i, theta_run, block_run in _column_runs(table.tobytes(), table.shape):
        J[:, i, theta_run] = blocks[:, i, block_run]
    return J


@lru_cache(maxsize=32)
def _column_runs(table: bytes, shape: tuple[int, ...]) -> tuple[tuple[int, slice, slice], ...]:
    """(chain, theta slice, block slice) of every run of consecutive theta columns in the
    index table (6, k) (given as bytes, cached: a Gauss-Newton loop places the same)."""
    out = []
    for i, cols in enumerate(np.frombuffer(table, dtype=np.intp).reshape(shape)):
        breaks = np.flatnonzero(np.diff(cols) != 1) + 1
        for run in np.split(np.arange(cols.size), breaks):
            first, last = int(run[0]), int(run[-1])
            out.append((i, slice(int(cols[first]), int(cols[last]) + 1), slice(first, last + 1)))
    return tuple(out)


def outside_stroke(stroke: tuple[float, float] | None, q: ArrayLike) -> BoolArray:
    """(n, 6) True where q (n, 6) is outside the stroke (never, without a stroke)."""
    q_arr = np.asarray(q, dtype=float)
    if stroke is None:
        return np.zeros(q_arr.shape, dtype=bool)
    out: BoolArray = (q_arr < stroke[0]) | (q_arr > stroke[1])
    return out


def check_stroke(chains: ChainSet, q: ArrayLike, unit: str) -> None:
    """WorkspaceError naming the first pose index and leg whose q (n, 6) leaves the stroke."""
    bad = outside_stroke(chains.stroke, q)
    if bad.any():
        j, i = (int(k) for k in np.argwhere(bad)[0])
        lo, hi = chains.stroke or (0.0, 0.0)
        value = float(np.asarray(q, dtype=float)[j, i])
        raise WorkspaceError(
            f"pose index {j}: leg {i + 1} needs q = {value:.6g} {unit}, outside the stroke "
            f"[{lo:g}, {hi:g}] {unit} ({int(bad.any(axis=1).sum())} of {bad.shape[0]} poses)"
        )


def unreachable(where: BoolArray, what: str, strict: bool = True) -> None:
    """WorkspaceError naming the first pose index and leg flagged in `where` (n, 6);
    nothing when not `strict`."""
    if strict and where.any():
        j, i = (int(k) for k in np.argwhere(where)[0])
        raise WorkspaceError(
            f"pose index {j}: leg {i + 1} cannot reach its platform joint ({what}; "
            f"{int(where.any(axis=1).sum())} of {where.shape[0]} poses unreachable)"
        )


# p (n, 3), R (n, 3, 3) as float arrays, shapes checked: calib.mechanism.ik's check.
poses = _poses


def actuators(q: ArrayLike) -> Array:
    """q (n, 6) as a float array, shape checked."""
    q_arr = np.asarray(q, dtype=float)
    if q_arr.ndim != 2 or q_arr.shape[1] != N_LEGS:
        raise ValueError(f"q: expected shape (n, {N_LEGS}), got {q_arr.shape}")
    return q_arr
