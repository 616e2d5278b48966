"""Calibration poses a run takes from a plan (a plan CSV, or planned in the run) instead
of drawing them, and the planner's trace that comes with them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.cli.plan import plan_metadata
from calib.errors import InputError
from calib.mechanism.rotations import matrix_to_quat
from calib.planning.poses import Plan, PlanContext

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PlanTrace:
    """The planner's criterion per exchange iteration (calib.planning.exchange.ExchangeRecord).

    Attributes:
        kind: "d" or "a" (calib.planning.exchange: both reported in m, smaller is better).
        restart: (k,) which start (0: the greedy one). iteration: (k,) pass (0: the start).
        criterion: (k,) the criterion after that pass [m].
        exchanges: (k,) design points replaced in the pass, or None when not recorded
            (a plan's sidecar keeps restart, iteration and criterion only).
    """

    kind: str
    restart: NDArray[np.int64]
    iteration: NDArray[np.int64]
    criterion: Array
    exchanges: NDArray[np.int64] | None = None


@dataclass(frozen=True, eq=False)
class PlannedPoses:
    """Calibration poses given by a plan instead of drawn at random.

    Attributes:
        source: the plan CSV, or PLANNED_IN_RUN.
        positions: (K, 3) platform origin in the base frame [m].
        quaternions: (K, 4) wxyz platform orientation in the base frame.
        settings: the planning settings (a plan's sidecar "plan" object without its
            trace; {} for a plan CSV without sidecar).
        trace: the criterion per exchange iteration; None when only the plan CSV is known.
    """

    source: str
    positions: Array
    quaternions: Array
    settings: dict[str, Any] = field(default_factory=dict)
    trace: PlanTrace | None = None

    def __post_init__(self) -> None:
        p = np.array(self.positions, dtype=float)
        q = np.array(self.quaternions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or q.shape != (p.shape[0], 4) or p.shape[0] < 1:
            raise InputError(f"{self.source}: expected (K, 3) positions and (K, 4) quaternions")
        for a in (p, q):
            a.setflags(write=False)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "quaternions", q)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """Where the poses come from, how many, the settings (JSON-serialisable)."""
        return {"source": self.source, "poses": len(self), "settings": self.settings}


PLANNED_IN_RUN = "planned in the run"


def planned_in_run(context: PlanContext, plan: Plan) -> PlannedPoses:
    """A plan made in the run: its poses, the keys of `calib plan`'s sidecar
    (calib.cli.plan.plan_metadata, so both kinds of plan read alike) without the trace,
    and the exchange's trace with the design points replaced per pass."""
    ex = plan.exchange
    trace = PlanTrace(
        context.options.criterion,
        np.array([r.restart for r in ex.trace], dtype=np.int64),
        np.array([r.iteration for r in ex.trace], dtype=np.int64),
        np.array([r.criterion for r in ex.trace], dtype=float),
        np.array([r.exchanges for r in ex.trace], dtype=np.int64),
    )
    settings = plan_metadata(context, plan)
    del settings["trace"]
    quats = matrix_to_quat(plan.poses.rotations)
    return PlannedPoses(PLANNED_IN_RUN, plan.poses.positions, quats, settings, trace)
