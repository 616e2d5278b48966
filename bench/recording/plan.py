"""The plan of a run with planned calibration poses: `PlanRecorder`.

A Recorder that also draws the planned poses in the 3D scene, distinct from the random
validation poses, and logs the planner's criterion per exchange iteration on its own
timeline (`exchange`, sequence: the pass, 0 the start design; one series per start).
The layout is the run's with two more tabs beside the bench: the planned poses against
the random validation targets (drawn there, not over the bench's platform, with labels on
hover only), and the criterion per pass as a static chart (bench.recording.chart: a view
cannot switch to the `exchange` timeline, where the series stay for anyone who does);
the text under /log/plan is one of its text blocks. A run without a plan never uses this
class.
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from numpy.typing import ArrayLike, NDArray

from bench.recording.blueprint import PLAN_CHART
from bench.recording.chart import Axis, Chart, Series
from bench.recording.common import LEG_COLORS, closed
from bench.recording.recorder import Recorder

Array = NDArray[np.float64]
EXCHANGE_TIMELINE = "exchange"
PLAN_SCENE = "world/plan"
PLAN_SERIES = "plan"
# Planned poses magenta, random validation poses cyan: apart from the designs' grey,
# green and orange and from the legs' colours.
PLANNED_COLOR = (230, 40, 200)
RANDOM_COLOR = (40, 200, 230)
_AXIS_COLORS = ((230, 30, 30), (30, 200, 30), (40, 80, 240))
_AXIS_LENGTH = 0.04  # [m] the triad drawn at each planned pose
_LEGEND_STARTS = 6  # more starts than this: no legend (it would cover the chart)


class PlanRecorder(Recorder):
    """The run's Recorder with the plan's content (module docstring)."""

    def log_planned_poses(
        self, p: ArrayLike, R: ArrayLike, platform_joints: ArrayLike, validation_p: ArrayLike
    ) -> None:
        """Static: each planned platform pose (p (K, 3) [m], R (K, 3, 3)) as its origin,
        axes triad and platform outline (joints a_i (6, 3) [m], platform frame) under
        PLAN_SCENE/planned; the random validation targets (m, 3) [m] as points under
        PLAN_SCENE/random_validation."""
        p_arr = np.asarray(p, dtype=float)
        R_arr = np.asarray(R, dtype=float)
        a = np.asarray(platform_joints, dtype=float)
        k = p_arr.shape[0]
        self._log(
            f"{PLAN_SCENE}/planned/origins",
            rr.Points3D(
                p_arr,
                colors=[PLANNED_COLOR],
                radii=0.007,
                labels=[f"planned {j + 1}" for j in range(k)],
                show_labels=False,
            ),
            static=True,
        )
        tops = p_arr[:, None, :] + np.einsum("njk,ik->nij", R_arr, a)
        self._log(
            f"{PLAN_SCENE}/planned/outlines",
            rr.LineStrips3D([closed(t) for t in tops], colors=[PLANNED_COLOR], radii=0.0015),
            static=True,
        )
        # Axis c of pose j runs from p_j along column c of R_j.
        ends = p_arr[:, None, :] + _AXIS_LENGTH * np.swapaxes(R_arr, 1, 2)
        strips = np.stack([np.repeat(p_arr[:, None, :], 3, axis=1), ends], axis=2)
        self._log(
            f"{PLAN_SCENE}/planned/axes",
            rr.LineStrips3D(strips.reshape(-1, 2, 3), colors=list(_AXIS_COLORS) * k, radii=0.001),
            static=True,
        )
        v = np.asarray(validation_p, dtype=float)
        self._log(
            f"{PLAN_SCENE}/random_validation",
            rr.Points3D(
                v,
                colors=[RANDOM_COLOR],
                radii=rr.Radius.ui_points(4.5),  # seen through the planned outlines
                labels=[f"validation {j + 1} (random)" for j in range(v.shape[0])],
                show_labels=False,
            ),
            static=True,
        )
        self.layout.plan = (k, v.shape[0])

    def log_plan_trace(
        self,
        kind: str,
        restart: ArrayLike,
        iteration: ArrayLike,
        criterion: ArrayLike,
        exchanges: ArrayLike | None = None,
    ) -> None:
        """The exchange's criterion (k,) [m] in um per pass on EXCHANGE_TIMELINE, one
        series per start under PLAN_SERIES/criterion_um/start_<r>; with `exchanges` (k,)
        the design points replaced per pass under PLAN_SERIES/exchanges/start_<r>."""
        r = np.asarray(restart, dtype=np.int64)
        it = np.asarray(iteration, dtype=np.int64)
        c = np.asarray(criterion, dtype=float) * 1e6
        x = None if exchanges is None else np.asarray(exchanges, dtype=float)
        self._criterion_chart(kind, r, it, c)
        for start in np.unique(r):
            rows = r == start
            series: list[tuple[str, Array, str]] = [
                ("criterion_um", c[rows], f"{kind.upper()}-criterion, start {start}")
            ]
            if x is not None:
                series.append(("exchanges", x[rows], f"exchanges, start {start}"))
            for name, values, title in series:
                entity = f"{PLAN_SERIES}/{name}/start_{start}"
                self._log(entity, rr.SeriesLines(names=[title]), static=True)
                self._columns(
                    entity,
                    [rr.TimeColumn(EXCHANGE_TIMELINE, sequence=it[rows])],
                    rr.Scalars.columns(scalars=values),
                    int(values.size),
                )

    def _criterion_chart(self, kind: str, restart: NDArray[np.int64], iteration: NDArray[np.int64],
                         criterion_um: Array) -> None:  # fmt: skip
        """The criterion [um] per pass, one line per start, as a static chart."""
        starts = np.unique(restart)
        series = [
            Series(
                f"start {start}" if starts.size <= _LEGEND_STARTS else "",
                iteration[restart == start].astype(float),
                criterion_um[restart == start],
                LEG_COLORS[j % len(LEG_COLORS)],
                marker=2.5,
            )
            for j, start in enumerate(starts)
        ]
        positive = bool(np.all(criterion_um > 0.0))
        chart = Chart(
            Axis("exchange pass (0: start design)", -0.3, float(iteration.max()) + 0.3),
            Axis.fit("µm", criterion_um, log=positive),
            series,
            caption=f"{starts.size} starts of the exchange, one line each",
        )
        scale = ", log" if positive else ""
        self.log_chart(PLAN_CHART, f"planner: {kind.upper()}-criterion [µm{scale}] per pass", chart)
