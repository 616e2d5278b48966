"""The configuration of a noise sweep and its seeding (see bench.sweep.experiment).

Every random draw of a sweep comes from `rng_for(seed, *key)`: numpy's SeedSequence with a
spawn key naming what the draw is for, never from execution order, so results do not
depend on the executor or the number of workers.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from bench.common.rules import (
    MAX_TRIALS,
    AnyDesign,
    check_hidden_errors,
    check_plausible_noise,
    check_plausible_rotation,
    check_pose_count,
    check_trial_count,
    minimum_poses,
)
from bench.sim.load import Loading
from bench.sim.real import HiddenErrors, HiddenTargets
from bench.sim.terms import HiddenTerms
from bench.sim.workspace import Workspace
from bench.sweep import chain_config
from bench.sweep.chain_config import check_architecture
from calib.errors import CalibError, InputError
from calib.estimation.methods import methods_for
from calib.files.chain_json import chain_design_to_dict
from calib.mechanism.design import Model, as_model, default_design
from calib.mechanism.frames import check_frame
from calib.mechanism.terms import parse_terms
from calib.observations.noise import PoseNoise
from calib.observations.points import PointNoise
from calib.observations.tracker import check_tracker

SIMULATORS: tuple[str, ...] = ("mujoco", "analytic")
# What a sweep compares, in table order: the paper's method, then the efficient estimator.
SWEEP_ESTIMATORS: tuple[str, ...] = ("paper", "gls")
# Seed-key namespaces: what a draw is for, so draws never collide or depend on order
# (a new namespace leaves every earlier draw as it was).
KEY_TRUTH, KEY_POSES, KEY_VALIDATION, KEY_NOISE, KEY_FRAMES, KEY_TARGETS = 1, 2, 3, 4, 5, 6
KEY_TERMS = 7
KEY_LOAD = 8
# Configuration of a point tracker: absent from a pose sweep's digest, which thus reads
# as before point trackers existed (its journal still resumes).
_POINT_FIELDS: tuple[str, ...] = ("tracker", "targets", "distance_coefficient", "target_sigma")
# The non-geometric terms' fields: absent from the digest of a sweep without them.
_TERM_FIELDS: tuple[str, ...] = ("thermal", "backlash", "temperature_drift", "terms")
# The loaded machine's fields: absent from the digest of a sweep without a payload.
_LOAD_FIELDS: tuple[str, ...] = ("payload", "leg_stiffness", "payload_levels")
# The architecture: absent from the digest of a UPS sweep, which reads as before.
_CHAIN_FIELDS: tuple[str, ...] = ("architecture",)


def log_levels(
    first: float, last: float, count: int, option: str = "--noise-pos-range"
) -> tuple[float, ...]:
    """`count` levels from `first` to `last`, evenly spaced in log10 (both > 0); errors
    name `option`."""
    if not (first > 0 and last > 0 and math.isfinite(first) and math.isfinite(last)):
        raise InputError(
            f"{option}: FIRST and LAST must be positive finite numbers, got {first!r} {last!r}"
        )
    if count < 1:
        raise InputError(f"{option}: COUNT must be a whole number >= 1, got {count!r}")
    if count > MAX_TRIALS:  # each level runs at least one trial
        raise InputError(
            f"{option}: COUNT {count} is more than the {MAX_TRIALS} trials a sweep runs"
        )
    if count == 1:
        return (float(first),)
    return tuple(float(v) for v in np.logspace(math.log10(first), math.log10(last), count))


# The command-line option of each field a user can get wrong (messages name the option).
OPTIONS: dict[str, str] = {
    "sigma_positions": "--noise-pos",
    "rotation_per_position": "--rot-per-pos",
    "sigma_encoder": "--noise-enc",
    "trials": "--trials",
    "poses": "--poses",
    "draws": "--draws",
    "validation_poses": "--validation-poses",
    "seed": "--seed",
    "tracker": "--tracker",
    "targets": "--targets",
    "distance_coefficient": "--noise-dist",
    "simulator": "--simulator",
}


def _listed(values: tuple[Any, ...]) -> str:
    """Values as the option takes them: comma-separated."""
    return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)


def _positive_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{OPTIONS[name]}: must be a whole number >= 1, got {value!r}")


def _nonnegative(name: str, value: object) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
        raise InputError(f"{OPTIONS[name]}: must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class SweepConfig:
    """Everything that determines a sweep's results (its hash guards the journal).

    Attributes:
        sigma_positions: tracker position sigmas [m], one per level (> 0); of each
            reflector coordinate with a point tracker.
        rotation_per_position: orientation sigma per position sigma [rad/m]
            (5 urad per um = 5.0); a point tracker measures no orientation.
        sigma_encoder: encoder noise [m], the same at every level (>= 0).
        trials: Monte Carlo trials per level, per draw and per number of poses.
        poses: numbers of calibration poses (each a separate scene).
        draws: hidden-error draws (scenes) per number of poses.
        validation_poses: fresh poses for the after-calibration pose error.
        model: 36, 42 or 48 parameters (UPS); 54 or 60 (PUS), 66 (RSS).
        seed: root seed of every draw.
        joint_sigma, offset_sigma: hidden errors of the joints and leg offsets [m].
        scale_sigma: hidden error std of the leg scales s_i - 1 [-] (needs model 48).
        frame: "base" (the tracker measures the platform frame in the base frame) or
            "tracker" (a target on the platform in the tracker's own frame; both frames
            hidden, drawn per draw, and identified: errors, bound and validation are then
            those of the gauge-fixed parameters, bench.sim.gauge_truth).
        workspace: the pose sampler (translation [m], rotation [rad] half-ranges).
        simulator: "mujoco" (the bench session settles every pose) or "analytic" (true
            inverse kinematics, the paper's simulation).
        tracker: "pose" (the target frame's pose) or "points" (a laser tracker reading
            `targets` reflectors at hidden positions, drawn per draw; only GLS can use
            them, judged against the gauge-fixed point bound, calib.statistics.fisher).
        targets: reflectors (>= 1). distance_coefficient: point noise growing with range
            [m per m] (std per coordinate sigma + coefficient * range).
        target_sigma: error of the reflectors' nominal positions per coordinate [m].
        thermal, backlash, temperature_drift: the hidden thermal growth [m/K] and lost
            motion [m] (bench.sim.terms.HiddenTerms, drawn per draw) and the campaign's
            warm-up [K]. terms: the terms GLS identifies too ("thermal,backlash"),
            judged against the bound of the extended model.
        architecture: "UPS", "PUS" or "RSS" (any case): the machine's chains; PUS and
            RSS sweeps take a pose tracker and no terms (bench.sweep.chain_config).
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
    scale_sigma: float = 0.0
    frame: str = "base"
    workspace: Workspace = field(default_factory=Workspace)
    simulator: str = "mujoco"
    tracker: str = "pose"
    targets: int = 1
    distance_coefficient: float = 0.0
    target_sigma: float = HiddenTargets().nominal_sigma
    thermal: float = 0.0
    backlash: float = 0.0
    temperature_drift: float = 0.0
    terms: str = ""
    payload: float = 0.0
    leg_stiffness: float = 0.0
    payload_levels: tuple[float, ...] = (1.0,)
    architecture: str = "UPS"

    @property
    def chains(self) -> bool:
        """True for a PUS or RSS machine (bench.sweep.chain_config)."""
        return self.architecture != "UPS"

    @property
    def loading(self) -> Loading:
        """The payload, the legs' springs (drawn per draw) and the levels (bench.sim.load)."""
        return Loading(self.payload, self.leg_stiffness, self.payload_levels)

    @property
    def hidden_terms(self) -> HiddenTerms:
        """The hidden thermal growth and backlash of every draw."""
        return HiddenTerms(self.thermal, self.backlash, self.temperature_drift)

    @property
    def term_names(self) -> tuple[str, ...]:
        """The terms identified, in the canonical order (calib.mechanism.terms)."""
        return parse_terms(self.terms)

    def _check_terms(self) -> None:
        self.hidden_terms.active  # noqa: B018 (constructing it checks the sizes)
        try:
            terms = self.term_names
        except CalibError as exc:
            raise InputError(f"--terms: {exc}") from None
        loaded = self.loading.active
        if "compliance" in terms and not loaded:
            raise InputError("--terms compliance: the bench needs --payload and --leg-stiffness")
        if loaded and self.simulator != "mujoco":
            raise InputError("--payload: the springs settle by physics: needs --simulator mujoco")
        if (terms or self.hidden_terms.active or loaded) and self.tracker != "pose":
            raise InputError("--terms, --thermal, --backlash, --payload: need the pose tracker")

    def __post_init__(self) -> None:
        levels = tuple(float(s) for s in self.sigma_positions)
        if not levels or not all(math.isfinite(s) and s > 0 for s in levels):
            raise InputError(f"--noise-pos: need positive values, got {_listed(levels) or 'none'}")
        object.__setattr__(self, "sigma_positions", levels)
        object.__setattr__(self, "poses", tuple(int(n) for n in self.poses))
        if not (
            isinstance(self.rotation_per_position, int | float)
            and math.isfinite(self.rotation_per_position)
            and self.rotation_per_position > 0
        ):
            raise InputError(
                f"--rot-per-pos: must be a positive finite number, got "
                f"{self.rotation_per_position!r}"
            )
        _nonnegative("sigma_encoder", self.sigma_encoder)
        for name in ("trials", "draws", "validation_poses"):
            _positive_int(name, getattr(self, name))
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InputError(f"--seed: must be a whole number >= 0, got {self.seed!r}")
        object.__setattr__(self, "architecture", check_architecture(self.architecture))
        if self.chains:
            chain_config.check_chain_sweep(self)
        else:
            chain_config.check_ups_model(self.model)
        check_frame(self.frame)
        check_tracker(self.tracker, "--tracker")
        _nonnegative("distance_coefficient", self.distance_coefficient)
        if self.tracker == "points":
            _positive_int("targets", self.targets)
            self.hidden_targets()
        elif self.distance_coefficient != 0:
            raise InputError(
                "--noise-dist: the pose tracker's weighting does not model noise growing "
                "with range; use --tracker points"
            )
        need = self._minimum_poses()
        if not self.poses or min(self.poses) < need:
            raise InputError(
                f"--poses: each count must be >= {need} (one more than the identification "
                f"needs), got {_listed(self.poses) or 'none'}"
            )
        check_pose_count("--poses", max(self.poses))
        check_pose_count("--validation-poses", self.validation_poses)
        total = len(self.sigma_positions) * len(self.poses) * self.draws * self.trials
        check_trial_count(
            f"--trials {self.trials} x --draws {self.draws} x {len(self.sigma_positions)} "
            f"noise level(s) x {len(self.poses)} pose count(s)",
            total,
        )
        if self.simulator not in SIMULATORS:
            raise InputError(
                f"--simulator: expected one of {', '.join(SIMULATORS)}, got {self.simulator!r}"
            )
        if not self.chains:  # a chain sweep's hidden errors: chain_config
            check_hidden_errors(self.model, self.offset_sigma, self.scale_sigma)
            self.hidden_errors()
            self._check_terms()
        self._check_noise()

    def _check_noise(self) -> None:
        """Noise figures a tracker and encoders of the design's size can have (rules)."""
        nominal = self.nominal_geometry()
        for sp in self.sigma_positions:
            check_plausible_noise("--noise-pos", sp, nominal)
        if self.architecture == "RSS":
            check_plausible_rotation("--noise-enc (RSS motor angles)", self.sigma_encoder)
        else:
            check_plausible_noise("--noise-enc", self.sigma_encoder, nominal)
        if self.tracker == "pose":
            rot = max(self.sigma_positions) * self.rotation_per_position
            check_plausible_rotation(
                f"--rot-per-pos {self.rotation_per_position:g} times --noise-pos "
                f"{max(self.sigma_positions):g}",
                rot,
            )

    def _minimum_poses(self) -> int:
        """One calibration pose more than the identification needs (bench.common.rules)."""
        if self.chains:
            return chain_config.minimum_chain_poses(self)
        return minimum_poses(self.calib_model, self.tracker, self.targets, self.frame)

    @property
    def error_size(self) -> int:
        """Entries of a trial's parameter error: theta, then 6 per identified term."""
        return self.model + 6 * len(self.term_names)

    @property
    def calib_model(self) -> Model:
        """`model` as the calib type (validated on construction)."""
        return as_model(self.model)

    def hidden_errors(self) -> HiddenErrors:
        """The error model of the hidden true designs."""
        return HiddenErrors(self.joint_sigma, self.offset_sigma, self.scale_sigma)

    def hidden_targets(self) -> HiddenTargets:
        """The reflectors' draw (point tracker)."""
        return HiddenTargets(self.targets, nominal_sigma=self.target_sigma)

    @property
    def estimators(self) -> tuple[str, ...]:
        """The estimators compared (names of calib.estimation.methods.REGISTRY): the paper's method
        against GLS; the paper's needs full poses, so points get GLS alone."""
        if self.terms:  # the paper's method takes no terms
            return ("gls",)
        if self.chains:
            return chain_config.chain_estimators(self)
        return tuple(name for name in SWEEP_ESTIMATORS if name in methods_for(self.tracker))

    def noise(self, level: int) -> PoseNoise:
        """The pose tracker's noise of level `level` (0-based)."""
        sp = self.sigma_positions[level]
        return PoseNoise(sp, sp * self.rotation_per_position, self.sigma_encoder)

    def point_noise(self, level: int) -> PointNoise:
        """The point tracker's noise of level `level` (0-based)."""
        sp = self.sigma_positions[level]
        return PointNoise(sp, self.distance_coefficient, self.sigma_encoder)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        if self.tracker == "pose":
            for name in _POINT_FIELDS:
                out.pop(name)
        if not (self.terms or self.hidden_terms.active or self.temperature_drift or self.payload):
            for name in _TERM_FIELDS:
                out.pop(name)
        if not self.payload:
            for name in _LOAD_FIELDS:
                out.pop(name)
        else:
            out["payload_levels"] = list(self.payload_levels)
        if not self.chains:
            for name in _CHAIN_FIELDS:
                out.pop(name)
        out["sigma_positions"] = list(self.sigma_positions)
        out["poses"] = list(self.poses)
        return out

    def digest(self) -> str:
        """SHA-256 of the canonical JSON of the configuration and the nominal design."""
        text = json.dumps(
            {"config": self.to_dict(), "nominal": self.nominal_dict()},
            sort_keys=True,
        )
        return hashlib.sha256(text.encode()).hexdigest()

    def nominal_geometry(self) -> AnyDesign:
        """The nominal design of the sweep's architecture (the bench's reference machine)."""
        return chain_config.nominal(self).design if self.chains else default_design()

    def nominal_dict(self) -> dict[str, Any]:
        """The nominal geometry's JSON object (the digest's)."""
        return chain_design_to_dict(self.nominal_geometry())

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
