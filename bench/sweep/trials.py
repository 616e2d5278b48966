"""One batch of a sweep's trials (run in a worker): draw the noise on a scene, identify
with each estimator, compare with the truth in the gauge, validate on the scene's
validation poses; a failed trial raises naming its level, poses, draw, trial, estimator
and stage (and the likely cause only when the noise is near its plausibility bound).

The loop over trials and estimators is one (run_trials); what differs between a UPS
scene and a PUS or RSS one (bench.sweep.chain_trials) is its TrialModel, chosen once per
task by the scene's kind.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from bench.common.rules import MAX_NOISE_FRACTION, MAX_ROTATION_NOISE, platform_radius
from bench.sim.gauge_truth import TruthInGauge
from bench.sim.points import PointTrackerModel
from bench.sim.sensors import EncoderModel
from bench.sweep.chain_scene import ChainScene
from bench.sweep.chain_trials import ChainTrials
from bench.sweep.config import KEY_NOISE, SweepConfig, rng_for
from bench.sweep.noisy import noisy_poses
from bench.sweep.records import EstimatorTrial, TrialRecord
from bench.sweep.scene import PoseScene, Scene
from calib.errors import CalibError, WorkspaceError
from calib.estimation.methods import METHODS
from calib.estimation.point_procedure import identify_points
from calib.estimation.registration import closed_form_frames
from calib.estimation.result import IdentificationResult, Status
from calib.estimation.terms_gls import TermModel, identify_gls_terms
from calib.mechanism.design import N_LEGS, Design, default_design
from calib.mechanism.fk import FKResult, forward_kinematics
from calib.mechanism.rotations import pose_error
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements


@dataclass(frozen=True, eq=False)
class TrialTask:
    """A batch of trials of one scene at one noise level (picklable, self-contained);
    `scene` a bench.sweep.scene.Scene or a bench.sweep.chain_scene.ChainScene."""

    config: SweepConfig
    scene: PoseScene
    level: int
    trials: tuple[int, ...]


class TrialModel(Protocol):
    """What run_trials needs of a scene's kind: the identifications of one trial's noisy
    data, the parameter error against the truth in the gauge, the validation poses."""

    def identifiers(
        self, level: int, rng: np.random.Generator
    ) -> dict[str, Callable[[], IdentificationResult]]:
        """Draw one trial's noise; per estimator, the identification of it."""
        ...

    def error(self, result: IdentificationResult) -> NDArray[np.float64]:
        """theta_hat - theta_true (p,) [SI] in the gauge of the identification."""
        ...

    def validation(
        self, result: IdentificationResult
    ) -> tuple[FKResult, NDArray[np.float64], NDArray[np.float64]]:
        """The identified model's FK of the validation actuators, and the true poses
        p (v, 3) [m], R (v, 3, 3) in the gauge it is compared with."""
        ...


def _identify_trial(
    config: SweepConfig, scene: Scene, level: int, rng: np.random.Generator
) -> dict[str, Callable[[], IdentificationResult]]:
    """Draw one trial's noise on the scene (tracker, then encoders); per estimator of the
    configuration, the identification of it (called by run_trials, which names the
    trial when one fails)."""
    nominal = default_design()
    encoder = EncoderModel(noise_sigma=config.sigma_encoder)
    if scene.targets is not None and scene.measured_points is not None:  # a point tracker's
        point_noise = config.point_noise(level)
        points = PointTrackerModel(point_noise.sigma_point, point_noise.distance_coefficient)
        y = points.sample(scene.measured_points, rng)
        pm = PointMeasurements(y, encoder.read(scene.encoders, rng))
        c = np.array(scene.targets.nominal)
        return {
            "gls": lambda: identify_points(
                nominal, c, pm, config.calib_model, point_noise, config.frame
            )
        }
    noise = config.noise(level)
    m = noisy_poses(config, level, scene, rng, scene.covariates)
    if config.terms:
        tm = TermModel(config.term_names, config.loading.settings)
        return {"gls": functools.partial(_gls_terms, nominal, m, config, noise, tm)}
    return {
        name: functools.partial(METHODS[name], nominal, m, config.calib_model, noise, config.frame)
        for name in config.estimators
    }


def _gls_terms(
    nominal: Design, m: Measurements, config: SweepConfig, noise: PoseNoise, tm: TermModel
) -> IdentificationResult:
    """GLS with the terms (the closed-form frames first in the tracker frame)."""
    frames = None
    if config.frame == "tracker":
        frames = closed_form_frames(nominal, m, "the trial's measurements")
    return identify_gls_terms(nominal, m, config.calib_model, noise, tm, frames)


def term_truth(config: SweepConfig, scene: Scene) -> NDArray[np.float64]:
    """The hidden coefficients of the terms identified, in parameter order (6 per term;
    zeros for a term identified but not hidden)."""
    zero = np.zeros(N_LEGS)
    parts = [scene.term_truth.get(t, zero) for t in config.term_names]
    return np.concatenate(parts) if parts else np.zeros(0)


class _UpsTrials:
    """The TrialModel of a UPS scene (pose or point tracker, terms)."""

    def __init__(self, config: SweepConfig, scene: Scene) -> None:
        self.config, self.scene = config, scene
        true_targets = None if scene.targets is None else scene.targets.true
        gauge = TruthInGauge.of(scene.true, default_design(), scene.frames, true_targets)
        self.truth = gauge.design.to_theta(config.calib_model)
        self.val = gauge.poses(scene.val_positions, scene.val_rotations)

    def identifiers(
        self, level: int, rng: np.random.Generator
    ) -> dict[str, Callable[[], IdentificationResult]]:
        return _identify_trial(self.config, self.scene, level, rng)

    def error(self, result: IdentificationResult) -> NDArray[np.float64]:
        err = result.theta - self.truth
        if result.terms is not None:
            err = np.concatenate([err, result.terms.vector() - term_truth(self.config, self.scene)])
        return err

    def validation(
        self, result: IdentificationResult
    ) -> tuple[FKResult, NDArray[np.float64], NDArray[np.float64]]:
        fk = forward_kinematics(result.design, self.scene.val_encoders, *self.val)
        return fk, *self.val


def trial_model(task: TrialTask) -> TrialModel:
    """The TrialModel of the task's scene (its kind decides, once per task)."""
    if isinstance(task.scene, Scene):
        return _UpsTrials(task.config, task.scene)
    if isinstance(task.scene, ChainScene):
        return ChainTrials(task.config, task.scene)
    raise TypeError(f"not a sweep scene: {type(task.scene).__name__}")


def run_trials(task: TrialTask) -> list[TrialRecord]:
    """Run a task's trials; one journal record per trial."""
    config, scene = task.config, task.scene
    model = trial_model(task)
    likely = noise_near_bound(config, task.level)
    records = []
    for trial in task.trials:
        key = (scene.n_index, task.level, scene.draw, trial)
        rng = rng_for(config.seed, KEY_NOISE, *key)
        estimators: dict[str, EstimatorTrial] = {}
        for name, identify in model.identifiers(task.level, rng).items():
            where = _trial_label(config, scene, task.level, trial, name)
            try:
                result = identify()
            except CalibError as exc:
                raise _trial_error(exc, f"{where}, identification: {exc}", likely) from None
            err = model.error(result)
            fk, val_p, val_R = model.validation(result)
            if not np.all(fk.ok):
                raise _trial_error(
                    WorkspaceError(""), f"{where}, validation: {_fk_failure(fk)}", likely
                ) from None
            pe = pose_error(fk.positions, fk.rotations, val_p, val_R)
            estimators[name] = EstimatorTrial(
                error=tuple(err.tolist()),
                z=tuple((err / result.parameter_std).tolist()),
                val_position_ms=float(np.mean(np.sum(pe[:, :3] ** 2, axis=1))),
                val_rotation_ms=float(np.mean(np.sum(pe[:, 3:] ** 2, axis=1))),
                iterations=result.iterations,
                converged=result.status == Status.CONVERGED,
            )
        records.append(TrialRecord(key, estimators))
    return records


# The likely cause of a failed trial, said once at the end of its message, and only when
# some sigma of the trial is near the bench's plausibility bound (bench.common.rules):
# above this fraction of it. Far below the bound the noise is no likely cause, and no
# guess is given.
NEAR_BOUND_FRACTION = 0.2
_LIKELY = (
    "; likely cause: the noise is too large for the design (the identified model is far "
    "off), or the noise is not given in metres (--noise-pos) and radians"
)


def noise_near_bound(config: SweepConfig, level: int) -> bool:
    """True when a sigma of level `level` (tracker position, encoder, tracker orientation)
    exceeds NEAR_BOUND_FRACTION of its plausibility bound (bench.common.rules)."""
    length_bound = MAX_NOISE_FRACTION * platform_radius(config.nominal_geometry())
    angles = [] if config.tracker == "points" else [config.noise(level).sigma_rotation]
    lengths = [config.sigma_positions[level]]
    # RSS motors are read in rad, every other actuator in m.
    (angles if config.architecture == "RSS" else lengths).append(config.sigma_encoder)
    return any(s > NEAR_BOUND_FRACTION * length_bound for s in lengths) or any(
        s > NEAR_BOUND_FRACTION * MAX_ROTATION_NOISE for s in angles
    )


def _trial_label(config: SweepConfig, scene: PoseScene, level: int, trial: int, name: str) -> str:
    """Which trial: its noise level (the --noise-pos value), poses, draw, trial, estimator."""
    return (
        f"sweep trial at --noise-pos {config.sigma_positions[level]:g} m (level "
        f"{level + 1} of {len(config.sigma_positions)}), {config.poses[scene.n_index]} poses, "
        f"draw {scene.draw + 1}, trial {trial + 1} of {config.trials}, estimator {name}"
    )


def _trial_error(exc: CalibError, message: str, likely: bool) -> CalibError:
    """`exc`'s kind with `message`, and the likely cause when `likely` (the noise near its
    bound: noise_near_bound)."""
    return reworded(exc, message + (_LIKELY if likely else ""))


def reworded(exc: CalibError, message: str) -> CalibError:
    """`exc`'s kind with `message` (CalibError when its kind takes more than a message)."""
    try:
        return type(exc)(message)
    except TypeError:
        return CalibError(message)


def _fk_failure(fk: FKResult) -> str:
    """Which validation poses the identified model's forward kinematics failed at (1-based)."""
    bad = np.flatnonzero(~fk.ok)
    first = ", ".join(str(int(i) + 1) for i in bad[:5])
    why = "near-singular Jacobian" if np.any(fk.singular[bad]) else "no convergence"
    return (
        f"forward kinematics of the identified model failed ({why}) at {bad.size} of "
        f"{fk.ok.size} validation poses (first: {first}, counting from 1)"
    )
