"""The `.rrd` of a noise sweep: error against noise, log-log, with the bound (`record_sweep`).

Two forms of the same figures. Series: log10 of every figure as a Scalar against the
timeline SWEEP_TIMELINE (log10 of the position sigma [m] in thousandths of a decade),
under /sweep/n<poses>/{rmse,z_rms,validation}/<estimator> (and angle_rmse, the
directions and angles [rad] of a PUS or RSS sweep), for anyone who plots them again.
Charts (bench.recording.chart), which the default layout shows: per number of
poses the parameter RMSE of each estimator beside the Cramer-Rao bound, in um against
the noise in um on log-log axes with decade ticks (readable without zooming, which the
series' axes of log10 numbers are not; a PUS or RSS sweep's lengths [um], then its
directions and angles [urad]), the z-score RMS, and the validation error; the table and
the configuration as text. Written atomically (bench.recording.stream).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from bench.recording.blueprint import sweep_blueprint
from bench.recording.chart import Axis, Chart, Series
from bench.recording.common import SIGMA, config_text
from bench.recording.stream import RecordingFile

SWEEP_TIMELINE = "log10_sigma_position_mdec"
# One colour per estimator across all charts; the bound grey, drawn wide beneath them.
_ESTIMATORS = {
    "gls": ("GLS (efficient)", (240, 140, 20)),
    "paper": ("paper's method", (40, 90, 210)),
}
_BOUND = ("Cramér-Rao bound", (120, 120, 120))


def _text(text: str) -> tuple[Any, Any]:
    """A TextLog and, in the same row, a monospaced TextDocument of `text`."""
    document = rr.TextDocument(f"```\n{text}\n```", media_type=rr.MediaType.MARKDOWN)
    return rr.TextLog(text), document


def table_text(rows: list[dict[str, Any]]) -> str:
    """The sweep's table in report units, 47 characters wide (it stands in a narrow
    panel): poses, sigma [um], estimator, RMSE and bound [um], their ratio, z-score RMS."""
    lines = ["poses  sigma est.     RMSE   bound ratio z RMS"]
    for r in rows:
        lines.append(
            f"{r['n_poses']:5d} {r['sigma_position'] * 1e6:6.3g} {r['estimator'][:5]:5s}"
            f" {r['rmse'] * 1e6:8.4g} {r['bound_std'] * 1e6:7.4g} {r['ratio']:5.2f}"
            f" {r['z_rms']:5.2f}"
        )
    return "\n".join(lines)


class _SweepFile(RecordingFile):
    """The sweep's recording: its layout is sent on close, as the run's."""

    timelines = (SWEEP_TIMELINE,)

    def __init__(self, path: str | os.PathLike[str], recording_id: str) -> None:
        super().__init__(path, None, recording_id)
        self.chart_rows: list[list[tuple[str, str, Chart]]] = []
        self.texts: list[tuple[str, str]] = []

    def series(self, rows: list[dict[str, Any]]) -> None:
        bounds_logged: set[tuple[str, int]] = set()
        for row in rows:
            self._rec.reset_time()
            x = round(1000 * math.log10(row["sigma_position"]))
            self._rec.set_time(SWEEP_TIMELINE, sequence=x)
            base = f"sweep/n{row['n_poses']}"
            name = row["estimator"]
            angles = row.get("angle_rmse") is not None  # a PUS or RSS sweep's [rad]
            self._log(f"{base}/rmse/{name}", rr.Scalars(math.log10(row["rmse"])))
            if angles:
                self._log(f"{base}/angle_rmse/{name}", rr.Scalars(math.log10(row["angle_rmse"])))
            if (base, x) not in bounds_logged:  # the bound is shared by the estimators' rows
                bounds_logged.add((base, x))
                self._log(f"{base}/rmse/bound", rr.Scalars(math.log10(row["bound_std"])))
                if angles:
                    bound = math.log10(row["angle_bound_std"])
                    self._log(f"{base}/angle_rmse/bound", rr.Scalars(bound))
            self._log(f"{base}/z_rms/{name}", rr.Scalars(row["z_rms"]))
            self._log(f"{base}/validation/{name}", rr.Scalars(math.log10(row["val_position_rms"])))
        self._rec.reset_time()

    def charts(self, n: int, rows: list[dict[str, Any]], trials: int) -> None:
        """The three charts of one number of poses `n` (rows: its rows); four for a PUS
        or RSS sweep (its directions and angles beside its lengths)."""
        sigma = np.array(sorted({r["sigma_position"] * 1e6 for r in rows}))
        names = [e for e in _ESTIMATORS if any(r["estimator"] == e for r in rows)]

        def column(name: str, key: str, scale: float = 1e6) -> np.ndarray[Any, Any]:
            by = {r["sigma_position"] * 1e6: r[key] for r in rows if r["estimator"] == name}
            return np.array([by.get(s, np.nan) * scale for s in sigma])

        x_axis = Axis.fit(f"tracker position noise {SIGMA} [µm]", sigma, log=True)

        def rmse_chart(prefix: str, unit: str) -> Chart:
            """Each estimator's `prefix`rmse beside `prefix`bound_std, x1e6 in `unit`."""
            bound = column(names[0], f"{prefix}bound_std")
            rmse = [Series(_ESTIMATORS[e][0], sigma, column(e, f"{prefix}rmse"),
                           _ESTIMATORS[e][1]) for e in names]  # fmt: skip
            ratios = ", ".join(
                f"{e} {np.nanmin(column(e, f'{prefix}ratio', 1.0)):.2f}-"
                f"{np.nanmax(column(e, f'{prefix}ratio', 1.0)):.2f}"
                for e in names
            )
            y_values = np.concatenate([bound, *[np.asarray(s.y, float) for s in rmse]])
            wide = Series(_BOUND[0], sigma, bound, _BOUND[1], width=4.0, marker=0.0,
                          draw_order=5.0)  # fmt: skip
            return Chart(
                x_axis, Axis.fit(unit, y_values, log=True), [wide, *rmse],
                caption=f"RMSE / bound: {ratios} ({trials} trials per level)",
            )  # fmt: skip

        # A PUS or RSS sweep: lengths [m] and directions and angles [rad] apart.
        chains = all(r.get("angle_rmse") is not None for r in rows)
        what = "length" if chains else "parameter"
        charts = [
            ("rmse", f"{what} RMSE and bound [µm] vs noise [µm], log-log, {n} poses",
             rmse_chart("", "µm")),
        ]  # fmt: skip
        if chains:
            charts.append((
                "angle_rmse",
                f"direction and angle RMSE and bound [µrad] vs noise [µm], log-log, {n} poses",
                rmse_chart("angle_", "µrad"),
            ))  # fmt: skip
        z = [Series(_ESTIMATORS[e][0], sigma, column(e, "z_rms", 1.0), _ESTIMATORS[e][1])
             for e in names]  # fmt: skip
        z_values = np.concatenate([[1.0], *[np.asarray(s.y, float) for s in z]])
        charts.append((
            "z_rms",
            f"z-score RMS [-], {n} poses",
            Chart(x_axis, Axis.fit("-", z_values), z,
                  references=[("", 1.0, _BOUND[1])], caption="1: the reported std is honest"),
        ))  # fmt: skip
        val = [Series(_ESTIMATORS[e][0], sigma, column(e, "val_position_rms"), _ESTIMATORS[e][1])
               for e in names]  # fmt: skip
        v_values = np.concatenate([np.asarray(s.y, float) for s in val])
        charts.append((
            "validation",
            f"validation RMS [µm], {n} poses",
            Chart(x_axis, Axis.fit("µm", v_values, log=True), val,
                  caption="after calibration, on fresh poses"),
        ))  # fmt: skip
        row = []
        for key, title, chart in charts:
            entity = f"charts/n{n}/{key}"
            self._log_chart(entity, chart)
            row.append((entity, title, chart))
        self.chart_rows.append(row)

    def text(self, name: str, title: str, text: str) -> None:
        self._log(f"log/{name}", *_text(text), static=True)
        self.texts.append((f"log/{name}", title))

    def _finish(self) -> rrb.Blueprint | None:
        return sweep_blueprint(self.chart_rows, self.texts, SWEEP_TIMELINE)


def record_sweep(path: str | os.PathLike[str], config: Any, rows: list[dict[str, Any]]) -> None:
    """Write the sweep's `.rrd` atomically: per number of poses, log10 RMSE per estimator
    and log10 bound against log10 sigma, the z-score RMS, and log10 validation error, as
    series and as charts; the table and the configuration as text.

    `config` is a bench.sweep.SweepConfig (its dict is logged as text); `rows` its table.
    """
    with _SweepFile(path, f"sweep-{config.digest()[:16]}") as rec:
        rec.text("sweep_table", "sweep table [µm]", table_text(rows))
        rec.text("sweep_config", "configuration [m, rad]", config_text(config.to_dict()))
        rec.series(rows)
        trials = int(getattr(config, "trials", 0)) or max(int(r["trials"]) for r in rows)
        for n in sorted({int(r["n_poses"]) for r in rows}):
            rec.charts(n, [r for r in rows if int(r["n_poses"]) == n], trials)
        rec.close()
