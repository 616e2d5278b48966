"""Configuration of one bench experiment (`python -m bench run`) and its seeds.

Seeds: the master seed is expanded by numpy's SeedSequence into one child seed per
random stream (hidden errors, calibration poses, validation poses, sensor noise, measuring
frames, point targets). SeedSequence.generate_state(k) gives word i independently of k,
so a stream appended at the end ("frames", "targets") leaves the earlier seeds unchanged;
the planner's stream (PLAN_STREAM, the word after them) is derived only by runs with a
plan, so the seeds of every other run stay as they were.

Calibration poses from a plan: `PlannedPoses` replaces the random calibration
poses (bench.run.campaign.read_plan reads and checks a plan CSV; `plan_poses` plans them in
the run), and its size replaces `poses`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.common.rules import (
    check_hidden_errors,
    check_plausible_noise,
    check_plausible_rotation,
    check_pose_count,
    minimum_poses,
)
from bench.run.paths import RunPaths
from bench.run.planned import PlannedPoses
from bench.sim.load import Loading
from bench.sim.points import PointTrackerModel
from bench.sim.real import HiddenErrors, HiddenTargets
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.terms import HiddenTerms
from bench.sim.workspace import Workspace
from calib.errors import CalibError, InputError
from calib.estimation.methods import DEFAULT_METHOD, METHODS, POINT_METHODS
from calib.mechanism.design import Model, as_model, check_model, default_design
from calib.mechanism.frames import check_frame
from calib.mechanism.terms import TermSettings, parse_terms
from calib.observations.poses import metadata_path
from calib.observations.tracker import check_tracker

SEED_STREAMS: tuple[str, ...] = (
    "hidden", "calibration_poses", "validation_poses", "noise", "frames", "targets",
)  # fmt: skip
# The streams a real machine's measurement file could know of (see the module docstring).
MEASUREMENT_SEEDS: tuple[str, ...] = ("calibration_poses", "noise")
DEFAULT_RECORDING = Path("recordings/run.rrd")
# Joint-centre errors of a few mm give pose errors of the magnitude the paper starts from
# (2-3 mm, 1e-3 rad before calibration). The bench's own default (HiddenErrors) is 1 mm;
# JOINT_SIGMA_NOTE says so in --help, the summary and the recording.
DEFAULT_JOINT_SIGMA = 3e-3  # [m]
JOINT_SIGMA_NOTE = (
    f"the run's default hidden joint-centre error, {DEFAULT_JOINT_SIGMA * 1e3:g} mm std per "
    "coordinate, is chosen for paper-scale before-calibration errors (a few mm); the bench's "
    f"own default (bench.sim.real.HiddenErrors) is {HiddenErrors().joint_sigma * 1e3:g} mm"
)
# Calibration poses should span the stroke: the wider the rotations, the better a_i and b_i
# separate (the per-chain Jacobian columns -u^T R and u^T differ only through R).
CALIBRATION_WORKSPACE = Workspace(translation=0.08, rotation=0.2)


Array = NDArray[np.float64]


def _option(name: str) -> str:
    """The command-line option of a field (`noise_pos` -> `--noise-pos`)."""
    return "--" + name.replace("_", "-")


# Words of SeedSequence(master).generate_state: the streams, then the planner's.
PLAN_STREAM = len(SEED_STREAMS)


@dataclass(frozen=True)
class RunConfig:
    """Configuration of one experiment.

    Attributes:
        seed: master seed.
        poses: calibration poses N (bench.common.rules: >= 7, 8, 9 for models 36, 42, 48).
        validation: validation poses M (>= 1).
        noise_pos: tracker position noise per axis [m] (in the tracker's axes); of each
            reflector's coordinates with a point tracker.
        noise_rot: tracker orientation noise per axis [rad] (in the tracker's axes); None:
            the pose tracker's default; a point tracker measures none (it must be None or 0).
        noise_dist: point tracker noise growing with range [m per m]: the std per
            coordinate is noise_pos + noise_dist * range (0 for the pose tracker, whose
            weighting does not model it).
        gravity: simulate gravity (off: the pure geometric case).
        model: 36 (joint centres), 42 (also the leg offsets) or 48 (also the leg scales).
        method: a key of calib.estimation.methods.METHODS.
        joint_sigma: hidden error std of each joint-centre coordinate [m].
        offset_sigma: hidden error std of each leg offset [m] (models 42, 48 fit it).
        scale_sigma: hidden error std of each leg scale s_i - 1 [-] (only model 48 fits
            it); 0 by default, so runs without it keep the machine of earlier versions.
        frame: "base", the tracker measures the platform frame in the base frame (the
            paper's ideal instrument); "tracker", it stands somewhere in the room and
            measures a target on the platform in its own frame (both hidden, seeded).
        tracker: "pose", a pose tracker (the target frame's position and orientation);
            "points", a laser tracker reading `targets` reflectors on the platform at
            hidden positions (seeded; their nominal positions are off by target_sigma).
        targets: reflectors of the point tracker (>= 1).
        target_sigma: error of the nominal reflector positions per coordinate [m].
        workspace: the sampler of calibration and validation poses.
        recording: the `.rrd` path; the CSV, nominal and result JSON go beside it with the
            same stem. None: write no files at all (library use).
        summary: summary JSON path; None: `<stem>.summary.json` beside the recording.
        plan: calibration poses from a plan (bench.run.campaign.read_plan); its size
            replaces `poses`. Validation poses stay random.
        plan_poses: plan this many calibration poses in the run (D-optimal over the
            workspace box, calib.planning.poses); replaces `poses`. Not with `plan`.
        thermal, backlash, temperature_drift, noise_temp: the hidden non-geometric
            terms' sizes [m/K], [m], the campaign's warm-up [K] and its sensor's noise [K]
            (bench.sim.terms.HiddenTerms); all 0 by default.
        terms: the terms identified too ("thermal,backlash", calib.mechanism.terms).
        payload: a body of this mass [kg] on the platform (bench.sim.load), gravity on it
            (bench.run.terms); leg_stiffness: the legs' springs [N/m] in series with the
            drives, each leg's compliance 1 / k_i hidden in [0.25, 1] / leg_stiffness;
            payload_levels: fractions of the payload cycled along the campaign (the CSV's
            `mass` column).
        pose_seed: the calibration poses from this master seed's stream instead of
            `seed`'s (the same machine measured on other poses: a held-out campaign).
    """

    seed: int = 0
    poses: int = 50
    validation: int = 20
    noise_pos: float = TrackerModel().position_sigma
    noise_rot: float | None = None
    gravity: bool = False
    model: int = 36
    method: str = DEFAULT_METHOD
    joint_sigma: float = DEFAULT_JOINT_SIGMA
    offset_sigma: float = HiddenErrors().offset_sigma
    scale_sigma: float = HiddenErrors().scale_sigma
    frame: str = "base"
    tracker: str = "pose"
    targets: int = 1
    target_sigma: float = HiddenTargets().nominal_sigma
    noise_dist: float = 0.0
    workspace: Workspace = field(default_factory=lambda: CALIBRATION_WORKSPACE)
    recording: Path | None = DEFAULT_RECORDING
    summary: Path | None = None
    plan: PlannedPoses | None = None
    plan_poses: int | None = None
    thermal: float = 0.0
    backlash: float = 0.0
    temperature_drift: float = 0.0
    noise_temp: float = 0.0
    terms: str = ""
    payload: float = 0.0
    leg_stiffness: float = 0.0
    payload_levels: tuple[float, ...] = (1.0,)
    pose_seed: int | None = None

    @property
    def loading(self) -> Loading:
        """The payload, the legs' springs and the levels (bench.sim.load)."""
        return Loading(self.payload, self.leg_stiffness, self.payload_levels)

    @property
    def term_settings(self) -> TermSettings:
        """What the run's nominal says of the terms: T_ref and, with a payload, the load."""
        return self.loading.settings

    @property
    def hidden_terms(self) -> HiddenTerms:
        """The hidden thermal growth and backlash of the machine (bench.sim.terms)."""
        return HiddenTerms(self.thermal, self.backlash, self.temperature_drift, self.noise_temp)

    def __post_init__(self) -> None:
        for name in ("seed", "pose_seed"):
            value = getattr(self, name)
            if (name == "seed" or value is not None) and not (
                isinstance(value, int) and value >= 0
            ):
                raise InputError(f"{_option(name)}: must be a whole number >= 0, got {value!r}")
        check_model(self.model)
        check_frame(self.frame)
        self._check_tracker()
        self._check_plan()
        need = minimum_poses(self.calib_model, self.tracker, self.targets, self.frame)
        where = "--plan-poses" if self.plan_poses is not None else "--poses"
        if self.plan is not None:
            where = f"{self.plan.source}: the plan's {self.poses} poses"
        if not (isinstance(self.poses, int) and self.poses >= need):
            targets = f" and {self.targets} target(s)" if self.tracker == "points" else ""
            raise InputError(
                f"{where}: need at least {need} calibration poses for model {self.model}"
                f"{targets} (one more than the identification needs), got {self.poses!r}"
            )
        if not (isinstance(self.validation, int) and self.validation >= 1):
            raise InputError(f"--validation: need at least 1 pose, got {self.validation!r}")
        check_pose_count(where, self.poses)
        check_pose_count("--validation", self.validation)
        if self.noise_rot is None:
            rot = TrackerModel().orientation_sigma if self.tracker == "pose" else 0.0
            object.__setattr__(self, "noise_rot", rot)
        for name in ("noise_pos", "noise_rot", "noise_dist"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InputError(f"{_option(name)}: must be a finite number >= 0, got {value!r}")
        check_plausible_noise("--noise-pos", self.noise_pos, default_design())
        check_plausible_rotation("--noise-rot", float(self.noise_rot or 0.0))
        if self.method not in METHODS:
            raise InputError(
                f"--method: unknown {self.method!r}; choose from {', '.join(sorted(METHODS))}"
            )
        HiddenErrors(self.joint_sigma, self.offset_sigma, self.scale_sigma)
        check_hidden_errors(self.model, self.offset_sigma, self.scale_sigma)
        self._check_terms()
        if self.recording is not None:
            object.__setattr__(self, "recording", Path(self.recording))
        if self.summary is not None:
            object.__setattr__(self, "summary", Path(self.summary))

    def _check_terms(self) -> None:
        """The hidden terms' sizes (HiddenTerms) and the identified terms: the bench
        realises thermal and backlash on pose trackers."""
        self.hidden_terms.active  # noqa: B018 (constructing it checks the sizes)
        try:
            terms = parse_terms(self.terms)
        except CalibError as exc:
            raise InputError(f"--terms: {exc}") from None
        self._check_load("compliance" in terms)
        loaded = self.payload > 0
        if (terms or self.hidden_terms.active or loaded) and self.tracker != "pose":
            raise InputError("--terms, --thermal, --backlash, --payload: need the pose tracker")

    def _check_load(self, compliance: bool) -> None:
        """The payload [kg], the legs' stiffness [N/m] and the payload levels."""
        self.loading  # noqa: B018 (constructing it checks them)
        if compliance and self.payload == 0:
            raise InputError("--terms compliance: the bench needs --payload and --leg-stiffness")

    def _check_plan(self) -> None:
        """A plan or plan_poses replaces `poses`; a plan file is no output of the run."""
        if self.plan is not None and self.plan_poses is not None:
            raise InputError("--plan-poses: --plan gives the poses already; give one or the other")
        if self.plan is not None:
            if not isinstance(self.plan, PlannedPoses):
                raise InputError(f"--plan: expected PlannedPoses, got {type(self.plan).__name__}")
            object.__setattr__(self, "poses", len(self.plan))
            source = Path(self.plan.source).resolve()
            paths = self.output_paths()
            for kind, path in () if paths is None else paths.items():
                if source in (path.resolve(), metadata_path(path).resolve()):
                    raise InputError(
                        f"{self.plan.source}: the run would overwrite the plan with its "
                        f"{kind} file; save the run elsewhere (--save)"
                    )
        elif self.plan_poses is not None:
            if isinstance(self.plan_poses, bool) or not isinstance(self.plan_poses, int):
                raise InputError(f"--plan-poses: expected a whole number, got {self.plan_poses!r}")
            object.__setattr__(self, "poses", self.plan_poses)

    def _check_tracker(self) -> None:
        """The tracker kind and the options that go with it (one-line errors)."""
        check_tracker(self.tracker, "--tracker")
        if self.tracker == "pose":
            if self.noise_dist != 0:
                raise InputError(
                    "--noise-dist: the pose tracker's weighting does not model noise growing "
                    "with range; use --tracker points"
                )
            return
        if not (
            isinstance(self.targets, int)
            and not isinstance(self.targets, bool)
            and self.targets > 0
        ):
            raise InputError(f"--targets: must be a whole number >= 1, got {self.targets!r}")
        HiddenTargets(self.targets, nominal_sigma=self.target_sigma)
        if self.method not in POINT_METHODS:
            raise InputError(
                f"--method: {self.method!r} needs full poses (the inverse-kinematic residual); "
                f"--tracker points takes {' or '.join(POINT_METHODS)}"
            )
        if self.noise_rot not in (None, 0, 0.0):
            raise InputError("--noise-rot: a point tracker measures no orientation; leave it unset")

    @property
    def calib_model(self) -> Model:
        """`model` as the calib type (checked on construction)."""
        return as_model(self.model)

    @property
    def hidden_errors(self) -> HiddenErrors:
        """The error model of the hidden true design."""
        return HiddenErrors(self.joint_sigma, self.offset_sigma, self.scale_sigma)

    @property
    def hidden_targets(self) -> HiddenTargets:
        """The reflectors' draw (point tracker)."""
        return HiddenTargets(self.targets, nominal_sigma=self.target_sigma)

    @property
    def pose_tracker(self) -> TrackerModel:
        """The pose tracker with this run's noise; in its own frame it stands at the origin."""
        rot = float(self.noise_rot or 0.0)
        if self.frame == "tracker":
            return TrackerModel(self.noise_pos, rot, location=(0.0, 0.0, 0.0))
        return TrackerModel(position_sigma=self.noise_pos, orientation_sigma=rot)

    @property
    def point_tracker(self) -> PointTrackerModel:
        """The point tracker with this run's noise."""
        return PointTrackerModel(self.noise_pos, self.noise_dist)

    @property
    def encoder(self) -> EncoderModel:
        """Ideal encoders (the paper's case: the drives are read exactly)."""
        return EncoderModel()

    def output_paths(self) -> RunPaths | None:
        """The files this run writes (None when `recording` is None)."""
        if self.recording is None:
            return None
        # The plan made in the run goes beside it, for `--plan` to repeat.
        return RunPaths.beside(Path(self.recording), self.summary, self.plan_poses is not None)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable configuration."""
        out = asdict(self)
        out["recording"] = None if self.recording is None else str(self.recording)
        out["summary"] = None if self.summary is None else str(self.summary)
        out["plan"] = None if self.plan is None else self.plan.to_dict()
        out["payload_levels"] = list(self.payload_levels)
        return out


def derive_seeds(seed: int) -> dict[str, int]:
    """One child seed (uint32) per random stream of SEED_STREAMS, from the master seed."""
    state = np.random.SeedSequence(seed).generate_state(len(SEED_STREAMS))
    return {name: int(s) for name, s in zip(SEED_STREAMS, state, strict=True)}


def plan_seed(seed: int) -> int:
    """The planner's seed (uint32) of a run with a plan (module docstring)."""
    return int(np.random.SeedSequence(seed).generate_state(PLAN_STREAM + 1)[PLAN_STREAM])
