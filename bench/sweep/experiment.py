"""Monte Carlo noise sweep: the paper's per-chain method against the efficient estimator.

For each number of poses and each hidden-error draw, one *scene* is simulated once: the
true design is drawn, the calibration and validation poses are sampled and settled on the
bench (MuJoCo, or the analytic inverse kinematics), and the noise-free true poses and
encoder readings are kept. Then, for each noise level and trial, tracker and encoder
noise are drawn on top (bench.sim.sensors), both estimators identify, and each trial records
per estimator the parameter error against the truth, its z-scores with the estimator's
own reported covariance, and the validation pose error (FK of the validation poses'
true leg lengths through the identified model against the true poses).

Definitions (per number of poses, level and estimator; e = theta_hat - theta_true):
    rmse          sqrt(mean over trials and parameters of e^2)                  [m]
    bound_std     sqrt(mean over trials of trace(CRB) / p), CRB at the truth     [m]
    ratio         rmse / bound_std (>= 1 up to Monte Carlo error; 1 = efficient)
    predicted_std the estimator's own theory: the CRB for GLS, the least-squares
                  sandwich covariance (calib.statistics.fisher.ols_covariance) for the paper  [m]
    z_rms         sqrt(mean of (e_k / reported std_k)^2): 1 when the reported
                  covariance is honest
    val_position_rms / val_rotation_rms  RMS pose error on the validation poses [m, rad]

With `tracker="points"` a laser tracker reads reflectors at hidden positions (drawn per
draw, their nominal positions a few mm off) instead of a pose; only GLS can use points
(calib.estimation.point_procedure: the paper's method needs full poses), the targets are identified
with the geometry and the bound is the gauge-fixed one of point data
(calib.statistics.fisher); even in the base frame the platform frame is then a gauge
(bench.sim.gauge_truth). With `frame="tracker"` the tracker stands somewhere in the room
(hidden frames drawn per draw) and both estimators identify the frames too; errors,
bound and validation are then those of the gauge-fixed parameters against the truth in
the same gauge (bench.sim.gauge_truth), and the paper's method registers the frames in
alternation with its chains (calib.estimation.alternation: its reported std take the frames as
known). With model 48,
rmse / bound_std / ratio are of the joints and offsets [m] and scale_rmse /
scale_bound_std / scale_ratio of the leg scales [-]; z_rms is over all parameters.

Every random draw comes from numpy.random.SeedSequence(seed, spawn_key=key) with a key
naming what it is for, never from execution order, so the tables are identical whatever
the executor and the number of workers. Each finished trial is appended (flushed and
fsynced) to a journal beside the outputs; a rerun on the same output resumes from it.

Outputs (sweep.json, sweep.csv, sweep.rrd) are written only when every trial has
finished, all three to temporaries first and then renamed over the old ones. A restart
(`restart=True`, `--restart`) discards the journal at the start but not an earlier
sweep's outputs: those stay until the new sweep replaces them, so a restart that fails
or is interrupted leaves them unchanged, and its message says they are kept and are the
earlier configuration's (their own sweep.json names it). A failed trial's message blames
the noise only when some sigma is near the bench's plausibility bound (above
NEAR_BOUND_FRACTION of it, bench.common.rules); otherwise it gives no guess.

With `architecture="PUS"` or `"RSS"` the machine is the bench's reference chain machine
(bench.sweep.chain_config: model 54, 60 or 66, a pose tracker, no terms): its scenes are
bench.sweep.chain_scene's, its trials bench.sweep.chain_trials's (GLS and, in the base
frame, the paper's per-chain method as `calib identify` runs them), its bound the chain
observation model's; rmse and bound_std are then of the lengths [m], angle_rmse and
angle_bound_std of the directions and angles [rad], and before_position_rms the nominal's
validation error.

Modules: bench.sweep.config (configuration, seeding), bench.sweep.scene (the simulated
truth), bench.sweep.chain_config, chain_scene and chain_trials (PUS and RSS machines),
bench.sweep.noisy (a trial's noisy data), bench.sweep.records (trial records and table
rows), bench.sweep.journal (resume),
bench.sweep.table (statistics), bench.recording (the `.rrd`, given the rows as dicts),
bench.sweep.executors (where trials run), bench.sweep.cli (the command line).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.common.outputs import Output, check_folder, check_outputs, make_folder, remove_folders
from bench.common.progress import NullProgress, ProgressLike
from bench.sweep.chain_scene import ChainScene, make_chain_scene
from bench.sweep.config import (
    SIMULATORS,
    SweepConfig,
    log_levels,
)
from bench.sweep.executors import Executor, SerialExecutor
from bench.sweep.journal import Journal
from bench.sweep.records import SweepRow
from bench.sweep.scene import Scene, make_scene
from bench.sweep.table import DEFINITIONS, aggregate, csv_text
from bench.sweep.trials import TrialTask, reworded, run_trials
from calib.errors import CalibError
from calib.files.atomic import atomic_path

__all__ = [
    "SIMULATORS", "Scene", "SweepConfig", "SweepOutcome", "SweepPaths",
    "SweepStoppedError", "TrialTask", "log_levels", "make_scene", "run_sweep", "run_trials",
]  # fmt: skip


# --- running -------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepPaths:
    """The files of a sweep in one folder: table JSON and CSV, recording, journal."""

    json: Path
    csv: Path
    rrd: Path
    journal: Path

    @classmethod
    def in_folder(cls, folder: Path) -> SweepPaths:
        """sweep.json, sweep.csv, sweep.rrd and sweep.journal.jsonl in `folder`."""
        return cls(*(folder / f"sweep.{ext}" for ext in ("json", "csv", "rrd", "journal.jsonl")))

    @classmethod
    def prepared(cls, folder: str | os.PathLike[str], option: str = "--out") -> SweepPaths:
        """The paths in `folder`, each checked by the output rule (bench.common.outputs)
        before any work; a missing folder is checked to be creatable, not created."""
        out = check_folder(folder, option)
        paths = cls.in_folder(out)
        check_outputs(
            [Output(option, p) for p in (paths.json, paths.csv, paths.rrd, paths.journal)],
            new_folders=() if out.is_dir() else (out,),
        )
        return paths

    def outputs(self) -> tuple[Path, Path, Path]:
        """The table JSON and CSV and the recording (what a finished sweep wrote)."""
        return self.json, self.csv, self.rrd


@dataclass(frozen=True, eq=False)
class SweepOutcome:
    """What a run did.

    Attributes:
        rows: the table (None when stopped before every trial finished).
        resumed: trials found finished in the journal at start.
        ran: trials run now.
        trial_seconds: wall time of the trials run now [s].
        executor: its name and worker count.
    """

    rows: list[SweepRow] | None
    resumed: int
    ran: int
    trial_seconds: float
    executor: str
    paths: SweepPaths


class SweepStoppedError(Exception):
    """Raised by the stop hook to end a run early (the journal keeps finished trials)."""


def _chunks(pending: list[tuple[int, int, int, int]], size: int) -> Iterator[list[tuple[int, ...]]]:
    group: list[tuple[int, ...]] = []
    for key in pending:
        if group and (key[:3] != group[0][:3] or len(group) == size):
            yield group
            group = []
        group.append(key)
    if group:
        yield group


def run_sweep(
    config: SweepConfig,
    folder: str | os.PathLike[str],
    executor: Executor | None = None,
    progress: ProgressLike | None = None,
    chunk: int = 4,
    stop_after: int | None = None,
    record: Callable[[Path, SweepConfig, list[dict[str, Any]]], None] | None = None,
    restart: bool = False,
) -> SweepOutcome:
    """Run (or resume) a sweep into `folder`; write the table JSON, CSV and recording.

    Args:
        executor: where trials run (default serial); results do not depend on it.
        progress: advanced once per finished trial.
        chunk: trials per task (scheduling only; results do not depend on it).
        stop_after: stop once this many trials have finished in this run (for tests
            and staged runs); outputs are then not written, the journal keeps them.
        record: writes the `.rrd` (default bench.recording.record_sweep).
        restart: discard the folder's journal (finished trials of an earlier sweep) at
            the start; an earlier sweep's outputs are replaced only when this one writes.

    The outputs are written together at the end: each to a temporary file beside it, and
    only when all three are written do they replace the old ones. A sweep that fails or
    is stopped therefore leaves an earlier sweep's outputs unchanged, and its error says
    they are kept (after a restart: the previous configuration's; kept_outputs_note).
    """
    paths = SweepPaths.prepared(folder)
    if restart:  # only the journal; the earlier outputs stay until the new ones replace them
        paths.journal.unlink(missing_ok=True)
    try:
        return _run(config, paths, executor, progress, chunk, stop_after, record)
    except CalibError as exc:
        note = kept_outputs_note(paths, restart)
        raise (reworded(exc, f"{exc}{note}") if note else exc) from None


def kept_outputs_note(paths: SweepPaths, restart: bool) -> str:
    """For the message of a sweep that failed or was stopped: the outputs in its folder
    (an earlier sweep's, since a sweep writes its own only once it has finished), kept
    unchanged; after a restart, of the previous configuration; "" when there are none."""
    kept = [p.name for p in paths.outputs() if p.exists()]
    if not kept:
        return ""
    whose = (
        "the previous configuration's, named in its sweep.json, not this command's"
        if restart
        else "its sweep.json names its configuration"
    )
    return (
        f"; the earlier sweep's {', '.join(kept)} in {paths.json.parent} are kept unchanged "
        f"({whose})"
    )


def _run(
    config: SweepConfig,
    paths: SweepPaths,
    executor: Executor | None,
    progress: ProgressLike | None,
    chunk: int,
    stop_after: int | None,
    record: Callable[[Path, SweepConfig, list[dict[str, Any]]], None] | None,
) -> SweepOutcome:
    """run_sweep once the paths are prepared (and a restart's journal discarded)."""
    ex = executor or SerialExecutor()
    bar = progress or NullProgress()
    created = make_folder(paths.journal.parent)
    try:
        journal = Journal(paths.journal, config)
    except BaseException:
        remove_folders(created)
        raise
    resumed = len(journal.done)
    try:
        scene_keys = [(n, d) for n in range(len(config.poses)) for d in range(config.draws)]
        scenes = {
            (s.n_index, s.draw): s
            for s in ex.map_unordered(_scene_task, [(config, n, d) for n, d in scene_keys])
        }
        pending = [k for k in config.trial_keys() if k not in journal.done]
        tasks = [
            TrialTask(config, scenes[(g[0][0], g[0][2])], g[0][1], tuple(k[3] for k in g))
            for g in _chunks(pending, max(1, chunk))
        ]
        bar.start("sweep trials", len(pending))
        ran = 0
        started = time.perf_counter()
        try:
            for records in ex.map_unordered(run_trials, tasks):
                journal.append(records)
                ran += len(records)
                bar.advance(len(records))
                if stop_after is not None and ran >= stop_after:
                    raise SweepStoppedError
        except SweepStoppedError:
            journal.close()
            return SweepOutcome(None, resumed, ran, time.perf_counter() - started, ex.name, paths)
        seconds = time.perf_counter() - started
        bar.finish(f"({resumed} resumed)" if resumed else "")
    except BaseException:
        journal.close()
        if not journal.done:  # nothing finished: nothing to resume, nothing left behind
            paths.journal.unlink(missing_ok=True)
            remove_folders(created)
        raise
    journal.close()
    rows = aggregate(config, scenes, journal.done)
    doc = {
        "config": config.to_dict(),
        "digest": config.digest(),
        "definitions": DEFINITIONS,
        "rows": [r.to_dict() for r in rows],
    }
    if record is None:
        from bench.recording import record_sweep

        record = record_sweep
    # All three to temporaries first: the old outputs are replaced only once every new one
    # is written (atomic_path replaces on leaving, and removes its temporary on an error).
    with contextlib.ExitStack() as stack:
        table, csv, rrd = (stack.enter_context(atomic_path(p)) for p in paths.outputs())
        # bench.recording reads the rows by key: plain dicts at that boundary.
        record(rrd, config, [r.to_dict() for r in rows])
        csv.write_text(csv_text(rows), encoding="utf-8")
        table.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return SweepOutcome(rows, resumed, ran, seconds, f"{ex.name} x{ex.workers}", paths)


def _scene_task(args: tuple[SweepConfig, int, int]) -> Scene | ChainScene:
    """Scene (n_index, draw) of the configuration's architecture."""
    try:
        if args[0].chains:
            return make_chain_scene(*args)
        return make_scene(*args)
    except CalibError:
        raise
    except Exception as exc:  # a simulator failure in a worker: name the scene
        raise CalibError(
            f"sweep scene (poses {args[0].poses[args[1]]}, draw {args[2]}): {exc}"
        ) from exc
