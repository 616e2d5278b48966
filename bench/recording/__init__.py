"""Rerun recordings of bench experiments: the only package that imports rerun.

Functions here take plain numpy data and calib dataclasses and log them: `Recorder` the
`.rrd` of one experiment (bench.recording.recorder), `record_sweep` that of a noise
sweep (bench.recording.sweep); bench.recording.common holds what both share. Each
recording carries a default layout built from what was logged (bench.recording.blueprint,
static charts of bench.recording.chart); bench.recording.readback reads it back and says
which views would be empty at first sight; bench.recording.accuracy computes the
workspace accuracy map's predicted std. Per-pose content goes out as columns, one
`send_columns` call per entity and batch (bench.recording.columns), holding the rows of
the per-pose `rr.log` loop that bench.recording.rows keeps as their reference.

Rerun stores geometry as float32 (about 1e-7 relative, so 0.1 um on a metre-scale scene),
so micrometre-level figures are logged as Scalars (float64), never read off the geometry.

Timelines: `pose` (sequence, the index of the pose in the bench session: calibration
poses first, then validation poses), `sim_time` (duration, simulated time at which the
pose settled) and `iteration` (sequence, identification iterations; 0 is the nominal).
The layouts open on `pose`: Rerun views cannot choose their timeline, so whatever is
plotted against something else is a static chart.
"""

from bench.recording.common import (
    APPLICATION_ID,
    DESIGN_COLORS,
    ITERATION_TIMELINE,
    LEG_COLORS,
    POSE_TIMELINE,
    SIM_TIMELINE,
    TIMELINES,
    RecordingInfo,
    magnification,
    read_rows,
)
from bench.recording.recorder import Recorder, default_blueprint
from bench.recording.sweep import SWEEP_TIMELINE, record_sweep

__all__ = [
    "APPLICATION_ID", "DESIGN_COLORS", "ITERATION_TIMELINE", "LEG_COLORS", "POSE_TIMELINE",
    "SIM_TIMELINE", "SWEEP_TIMELINE", "TIMELINES", "Recorder", "RecordingInfo",
    "default_blueprint", "magnification", "read_rows", "record_sweep",
]  # fmt: skip
