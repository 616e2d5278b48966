"""Monte Carlo noise sweep: the paper's per-chain method against the efficient estimator.

For each number of poses and each hidden-error draw, one *scene* is simulated once: the
true design is drawn, the calibration and validation poses are sampled and settled on the
bench (MuJoCo, or the analytic inverse kinematics), and the noise-free true poses and
encoder readings are kept. Then, for each noise level and trial, tracker and encoder
noise are drawn on top (bench.sensors), both estimators identify, and each trial records
per estimator the parameter error against the truth, its z-scores with the estimator's
own reported covariance, and the validation pose error (FK of the validation poses'
true leg lengths through the identified model against the true poses).

Definitions (per number of poses, level and estimator; e = theta_hat - theta_true):
    rmse          sqrt(mean over trials and parameters of e^2)                  [m]
    bound_std     sqrt(mean over trials of trace(CRB) / p), CRB at the truth     [m]
    ratio         rmse / bound_std (>= 1 up to Monte Carlo error; 1 = efficient)
    predicted_std the estimator's own theory: the CRB for GLS, the least-squares
                  sandwich covariance (calib.fisher.ols_covariance) for the paper  [m]
    z_rms         sqrt(mean of (e_k / reported std_k)^2): 1 when the reported
                  covariance is honest
    val_position_rms / val_rotation_rms  RMS pose error on the validation poses [m, rad]

Every random draw comes from numpy.random.SeedSequence(seed, spawn_key=key) with a key
naming what it is for, never from execution order, so the tables are identical whatever
the executor and the number of workers. Each finished trial is appended (flushed and
fsynced) to a journal beside the outputs; a rerun on the same output resumes from it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.executors import Executor, SerialExecutor
from bench.progress import NullProgress, ProgressLike
from bench.real import HiddenErrors
from bench.sensors import EncoderModel, TrackerModel
from bench.workspace import Workspace
from calib.atomic import atomic_write_text
from calib.errors import CalibError, InputError
from calib.fisher import cramer_rao_bound, ols_covariance
from calib.fk import forward_kinematics
from calib.geometry import Design, Model, check_model, default_design
from calib.geometry_io import design_to_dict
from calib.gls import identify_gls
from calib.identify import identify_paper
from calib.kinematics import inverse_kinematics
from calib.measurements import Measurements
from calib.noise import PoseNoise
from calib.rotations import pose_error, quat_to_matrix

Array = NDArray[np.float64]
ESTIMATORS: tuple[str, ...] = ("paper", "gls")
SIMULATORS: tuple[str, ...] = ("mujoco", "analytic")
JOURNAL_VERSION = 1
# Seed-key namespaces: what a draw is for, so draws never collide or depend on order.
_KEY_TRUTH, _KEY_POSES, _KEY_VALIDATION, _KEY_NOISE = 1, 2, 3, 4
CSV_COLUMNS: tuple[str, ...] = (
    "n_poses", "sigma_position", "sigma_rotation", "sigma_encoder", "estimator", "trials",
    "rmse", "bound_std", "ratio", "predicted_std", "rmse_over_predicted", "z_rms",
    "val_position_rms", "val_rotation_rms", "mean_iterations", "converged_fraction",
)  # fmt: skip


def log_levels(first: float, last: float, count: int) -> tuple[float, ...]:
    """`count` levels from `first` to `last`, evenly spaced in log10 (both > 0)."""
    if not (first > 0 and last > 0 and math.isfinite(first) and math.isfinite(last)):
        raise InputError(f"log range: bounds must be positive, got {first!r}..{last!r}")
    if count < 1:
        raise InputError(f"log range: count must be >= 1, got {count!r}")
    if count == 1:
        return (float(first),)
    return tuple(float(v) for v in np.logspace(math.log10(first), math.log10(last), count))


@dataclass(frozen=True)
class SweepConfig:
    """Everything that determines a sweep's results (its hash guards the journal).

    Attributes:
        sigma_positions: tracker position sigmas [m], one per level (> 0).
        rotation_per_position: orientation sigma per position sigma [rad/m]
            (5 urad per um = 5.0).
        sigma_encoder: encoder noise [m], the same at every level (>= 0).
        trials: Monte Carlo trials per level, per draw and per number of poses.
        poses: numbers of calibration poses (each a separate scene).
        draws: hidden-error draws (scenes) per number of poses.
        validation_poses: fresh poses for the after-calibration pose error.
        model: 36 or 42 parameters.
        seed: root seed of every draw.
        joint_sigma, offset_sigma: hidden errors of the joints and leg offsets [m].
        workspace: the pose sampler (translation [m], rotation [rad] half-ranges).
        simulator: "mujoco" (the bench session settles every pose) or "analytic" (true
            inverse kinematics, the paper's simulation).
    """

    sigma_positions: tuple[float, ...]
    rotation_per_position: float = 5.0
    sigma_encoder: float = 0.0
    trials: int = 20
    poses: tuple[int, ...] = (60,)
    draws: int = 1
    validation_poses: int = 20
    model: int = 36
    seed: int = 0
    joint_sigma: float = 1e-3
    offset_sigma: float = 0.0
    workspace: Workspace = field(default_factory=Workspace)
    simulator: str = "mujoco"

    def __post_init__(self) -> None:
        levels = tuple(float(s) for s in self.sigma_positions)
        if not levels or not all(math.isfinite(s) and s > 0 for s in levels):
            raise InputError(f"sweep sigma_positions: need positive values, got {levels!r}")
        object.__setattr__(self, "sigma_positions", levels)
        object.__setattr__(self, "poses", tuple(int(n) for n in self.poses))
        if not (math.isfinite(self.rotation_per_position) and self.rotation_per_position > 0):
            raise InputError("sweep rotation_per_position: must be > 0 rad/m")
        if not (math.isfinite(self.sigma_encoder) and self.sigma_encoder >= 0):
            raise InputError("sweep sigma_encoder: must be >= 0 m")
        for name in ("trials", "draws", "validation_poses"):
            if getattr(self, name) < 1:
                raise InputError(f"sweep {name}: must be >= 1, got {getattr(self, name)!r}")
        check_model(self.model)
        need = 7 if self.model == 42 else 6
        if not self.poses or min(self.poses) < need:
            raise InputError(f"sweep poses: each count must be >= {need}, got {self.poses!r}")
        if self.model == 36 and self.offset_sigma > 0:
            raise InputError(
                "sweep offset_sigma: the 36-parameter model cannot absorb leg-offset errors; "
                "use model 42"
            )
        HiddenErrors(self.joint_sigma, self.offset_sigma)
        if self.simulator not in SIMULATORS:
            raise InputError(
                f"sweep simulator: expected one of {SIMULATORS}, got {self.simulator!r}"
            )

    def noise(self, level: int) -> PoseNoise:
        """The noise of level `level` (0-based)."""
        sp = self.sigma_positions[level]
        return PoseNoise(sp, sp * self.rotation_per_position, self.sigma_encoder)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["sigma_positions"] = list(self.sigma_positions)
        out["poses"] = list(self.poses)
        return out

    def digest(self) -> str:
        """SHA-256 of the canonical JSON of the configuration and the nominal design."""
        text = json.dumps(
            {"config": self.to_dict(), "nominal": design_to_dict(default_design())},
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()

    def trial_keys(self) -> list[tuple[int, int, int, int]]:
        """Every trial key (pose-count index, level, draw, trial), in table order."""
        return [
            (n, level, draw, trial)
            for n in range(len(self.poses))
            for level in range(len(self.sigma_positions))
            for draw in range(self.draws)
            for trial in range(self.trials)
        ]


def rng_for(seed: int, *key: int) -> np.random.Generator:
    """A generator determined by (seed, key) alone."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


@dataclass(frozen=True, eq=False)
class Scene:
    """One simulated hidden-error draw and pose set: the noise-free truth.

    Attributes:
        n_index, draw: which scene.
        true: the hidden true design.
        positions (n, 3) [m], quaternions (n, 4) wxyz, encoders (n, 6) [m]: settled
            calibration poses and readings, noise-free.
        val_positions (v, 3) [m], val_rotations (v, 3, 3), val_encoders (v, 6) [m]:
            validation poses and their true leg displacements.
    """

    n_index: int
    draw: int
    true: Design
    positions: Array
    quaternions: Array
    encoders: Array
    val_positions: Array
    val_rotations: Array
    val_encoders: Array


def make_scene(config: SweepConfig, n_index: int, draw: int) -> Scene:
    """Simulate scene (n_index, draw) once: draw the truth, sample and settle the poses."""
    nominal = default_design()
    errors = HiddenErrors(config.joint_sigma, config.offset_sigma)
    true = errors.draw(nominal, rng_for(config.seed, _KEY_TRUTH, draw))
    n = config.poses[n_index]
    p, quat = config.workspace.sample(nominal, n, rng_for(config.seed, _KEY_POSES, draw, n))
    vp, vquat = config.workspace.sample(
        nominal, config.validation_poses, rng_for(config.seed, _KEY_VALIDATION, draw)
    )
    vR = quat_to_matrix(vquat)
    if config.simulator == "mujoco":
        from bench.real import RealPlatform
        from bench.session import Session

        session = Session(RealPlatform(nominal, true, config.seed, errors), threads=1)
        settled = session.settle_poses(p, quat)
        p, quat, q = settled.positions, settled.quaternions, settled.encoders
    else:
        q = inverse_kinematics(true, p, quat_to_matrix(quat))
    return Scene(n_index, draw, true, p, quat, q, vp, vR, inverse_kinematics(true, vp, vR))


@dataclass(frozen=True, eq=False)
class TrialTask:
    """A batch of trials of one scene at one noise level (picklable, self-contained)."""

    config: SweepConfig
    scene: Scene
    level: int
    trials: tuple[int, ...]


def _estimate(name: str, nominal: Design, m: Measurements, model: Model, noise: PoseNoise) -> Any:
    if name == "gls":
        return identify_gls(nominal, m, model, noise)
    return identify_paper(nominal, m, model)


def run_trials(task: TrialTask) -> list[dict[str, Any]]:
    """Run a task's trials; one journal record per trial (plain JSON data)."""
    config, scene = task.config, task.scene
    model: Model = 42 if config.model == 42 else 36
    noise = config.noise(task.level)
    tracker = TrackerModel(
        position_sigma=noise.sigma_position, orientation_sigma=noise.sigma_rotation
    )
    encoder = EncoderModel(noise_sigma=noise.sigma_encoder)
    nominal = default_design()
    truth = scene.true.to_theta(model)
    records = []
    for trial in task.trials:
        key = (scene.n_index, task.level, scene.draw, trial)
        rng = rng_for(config.seed, _KEY_NOISE, *key)
        p, quat = tracker.sample(scene.positions, scene.quaternions, rng)
        m = Measurements(p, quat, encoder.read(scene.encoders, rng))
        out: dict[str, Any] = {"key": list(key)}
        for name in ESTIMATORS:
            result = _estimate(name, nominal, m, model, noise)
            err = result.theta - truth
            fk = forward_kinematics(
                result.design, scene.val_encoders, scene.val_positions, scene.val_rotations
            ).raise_on_failure()
            pe = pose_error(fk.positions, fk.rotations, scene.val_positions, scene.val_rotations)
            out[name] = {
                "error": err.tolist(),
                "z": (err / result.parameter_std).tolist(),
                "val_position_ms": float(np.mean(np.sum(pe[:, :3] ** 2, axis=1))),
                "val_rotation_ms": float(np.mean(np.sum(pe[:, 3:] ** 2, axis=1))),
                "iterations": result.iterations,
                "converged": result.status == "converged",
            }
        records.append(out)
    return records


# --- journal -------------------------------------------------------------------------


class Journal:
    """Append-only JSON lines beside the outputs: a header, then one line per trial.

    Each line is flushed and fsynced before the trial counts as done; a torn last line
    (a crash mid-write) is ignored on reading.
    """

    def __init__(self, path: Path, config: SweepConfig) -> None:
        self.path = path
        self.digest = config.digest()
        self.done: dict[tuple[int, ...], dict[str, Any]] = {}
        if path.exists():
            self._read(config)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            header = {"journal": JOURNAL_VERSION, "digest": self.digest, "config": config.to_dict()}
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(header) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        self._fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close())

    def _read(self, config: SweepConfig) -> None:
        lines = self.path.read_text(encoding="utf-8").split("\n")
        try:
            header = json.loads(lines[0])
        except ValueError:
            raise InputError(f"{self.path}: not a sweep journal (unreadable header)") from None
        if not isinstance(header, dict) or header.get("journal") != JOURNAL_VERSION:
            raise InputError(f"{self.path}: not a sweep journal of version {JOURNAL_VERSION}")
        if header.get("digest") != self.digest:
            raise InputError(
                f"{self.path}: journal of another sweep configuration; use a new output "
                "folder or delete the journal to start over"
            )
        valid = set(map(tuple, config.trial_keys()))
        body = lines[1:]
        for k, line in enumerate(body):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except ValueError:
                if all(not rest.strip() for rest in body[k + 1 :]):
                    break  # torn final line: that trial is simply redone
                raise InputError(f"{self.path}: line {k + 2}: corrupt journal record") from None
            key = tuple(record["key"])
            if key not in valid:
                raise InputError(f"{self.path}: line {k + 2}: trial key {key} not in this sweep")
            self.done[key] = record
        # Drop a torn tail so later appends start on a fresh line.
        text = "\n".join(json.dumps(r) for r in [header, *self.done.values()]) + "\n"
        atomic_write_text(self.path, text)

    def append(self, records: Iterable[dict[str, Any]]) -> None:
        for record in records:
            self._fh.write(json.dumps(record) + "\n")
            self.done[tuple(record["key"])] = record
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


# --- aggregation ---------------------------------------------------------------------


def aggregate(
    config: SweepConfig, scenes: dict[tuple[int, int], Scene], done: dict[tuple[int, ...], Any]
) -> list[dict[str, Any]]:
    """The table: one row per (number of poses, level, estimator), in a fixed order."""
    model: Model = 42 if config.model == 42 else 36
    rows = []
    for n_index, n_poses in enumerate(config.poses):
        for level in range(len(config.sigma_positions)):
            noise = config.noise(level)
            crb_tr, ols_tr = [], []
            for draw in range(config.draws):
                s = scenes[(n_index, draw)]
                R = quat_to_matrix(s.quaternions)
                crb_tr.append(np.trace(cramer_rao_bound(s.true, s.positions, R, noise, model)))
                ols_tr.append(np.trace(ols_covariance(s.true, s.positions, R, noise, model)))
            keys = [
                (n_index, level, d, t) for d in range(config.draws) for t in range(config.trials)
            ]
            records = [done[k] for k in keys]
            bound = math.sqrt(float(np.mean(crb_tr)) / model)
            for name in ESTIMATORS:
                err = np.array([r[name]["error"] for r in records])
                z = np.array([r[name]["z"] for r in records])
                rmse = math.sqrt(float(np.mean(err**2)))
                traces = crb_tr if name == "gls" else ols_tr
                predicted = math.sqrt(float(np.mean(traces)) / model)
                rows.append(
                    {
                        "n_poses": n_poses,
                        "sigma_position": noise.sigma_position,
                        "sigma_rotation": noise.sigma_rotation,
                        "sigma_encoder": noise.sigma_encoder,
                        "estimator": name,
                        "trials": len(records),
                        "rmse": rmse,
                        "bound_std": bound,
                        "ratio": rmse / bound,
                        "predicted_std": predicted,
                        "rmse_over_predicted": rmse / predicted,
                        "z_rms": math.sqrt(float(np.mean(z**2))),
                        "val_position_rms": math.sqrt(
                            float(np.mean([r[name]["val_position_ms"] for r in records]))
                        ),
                        "val_rotation_rms": math.sqrt(
                            float(np.mean([r[name]["val_rotation_ms"] for r in records]))
                        ),
                        "mean_iterations": float(np.mean([r[name]["iterations"] for r in records])),
                        "converged_fraction": float(
                            np.mean([r[name]["converged"] for r in records])
                        ),
                    }
                )
    return rows


def csv_text(rows: list[dict[str, Any]]) -> str:
    """The table as CSV (floats in repr precision)."""
    lines = [",".join(CSV_COLUMNS)]
    for row in rows:
        lines.append(
            ",".join(
                repr(row[c]) if isinstance(row[c], float) else str(row[c]) for c in CSV_COLUMNS
            )
        )
    return "\n".join(lines) + "\n"


# --- running -------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepPaths:
    """The files of a sweep in `folder`: table JSON and CSV, recording, journal."""

    folder: Path

    @property
    def json(self) -> Path:
        return self.folder / "sweep.json"

    @property
    def csv(self) -> Path:
        return self.folder / "sweep.csv"

    @property
    def rrd(self) -> Path:
        return self.folder / "sweep.rrd"

    @property
    def journal(self) -> Path:
        return self.folder / "sweep.journal.jsonl"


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

    rows: list[dict[str, Any]] | None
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
) -> SweepOutcome:
    """Run (or resume) a sweep into `folder`; write the table JSON, CSV and recording.

    Args:
        executor: where trials run (default serial); results do not depend on it.
        progress: advanced once per finished trial.
        chunk: trials per task (scheduling only; results do not depend on it).
        stop_after: stop once this many trials have finished in this run (for tests
            and staged runs); outputs are then not written, the journal keeps them.
        record: writes the `.rrd` (default bench.recording.record_sweep).
    """
    paths = SweepPaths(Path(folder))
    ex = executor or SerialExecutor()
    bar = progress or NullProgress()
    journal = Journal(paths.journal, config)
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
            return SweepOutcome(None, resumed, ran, time.perf_counter() - started, ex.name, paths)
        seconds = time.perf_counter() - started
        bar.finish(f"({resumed} resumed)" if resumed else "")
    finally:
        journal.close()
    rows = aggregate(config, scenes, journal.done)
    doc = {
        "config": config.to_dict(),
        "digest": config.digest(),
        "definitions": DEFINITIONS,
        "rows": rows,
    }
    if record is None:
        from bench.recording import record_sweep

        record = record_sweep
    record(paths.rrd, config, rows)
    atomic_write_text(paths.csv, csv_text(rows))
    atomic_write_text(paths.json, json.dumps(doc, indent=2) + "\n")
    return SweepOutcome(rows, resumed, ran, seconds, f"{ex.name} x{ex.workers}", paths)


def _scene_task(args: tuple[SweepConfig, int, int]) -> Scene:
    try:
        return make_scene(*args)
    except CalibError:
        raise
    except Exception as exc:  # a simulator failure in a worker: name the scene
        raise CalibError(
            f"sweep scene (poses {args[0].poses[args[1]]}, draw {args[2]}): {exc}"
        ) from exc


DEFINITIONS: dict[str, str] = {
    "rmse": "sqrt(mean over trials and parameters of (theta_hat - theta_true)^2) [m]",
    "bound_std": "sqrt(mean over trials of trace(CRB)/p), CRB at the truth [m]",
    "ratio": "rmse / bound_std",
    "predicted_std": "estimator's own theory: CRB (gls), least-squares sandwich (paper) [m]",
    "z_rms": "sqrt(mean of (error / reported std)^2) over trials and parameters",
    "val_position_rms": "RMS position error on the validation poses after calibration [m]",
    "val_rotation_rms": "RMS rotation error on the validation poses after calibration [rad]",
}
