"""The calibration poses of a PUS or RSS run: a plan CSV's, planned in the run, or random.

By default a chain run plans its `poses` D-optimal poses (calib.planning.poses on the
nominal chains) over the chains' default box, +-0.3 of the platform radius and
+-0.2 rad about home (calib.planning.chain_information.chain_translation: the reachable
workspace inside the stroke margins), for the run's noise, model and frame. The random
poses of bench.measure.campaign (+-10 % of the radius, +-0.1 rad) leave the parameters
poorly separated: measured on the reference machines at 50 poses, the whitened
Jacobian's condition number is 6.9e3 (PUS) and 1.8e4 (RSS) against 367 for UPS (README,
"Other architectures").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bench.run.planned import PlannedPoses, planned_in_run
from calib.cli.plan_args import DEFAULT_ROTATION
from calib.errors import InputError
from calib.estimation.methods import ASSUMED_NOISE
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.noise import PoseNoise
from calib.planning.candidates import PoseBox
from calib.planning.chain_information import chain_translation
from calib.planning.poses import PlanOptions, plan_poses, planning_context

Array = NDArray[np.float64]
POSE_CHOICES = ("planned", "random")
# The planner's candidates in a run: measured on the RSS reference at 50 poses, 1000 plan
# in half the time of `calib plan`'s 2000 (2.2 s against 4.9 s with start-up) with rms
# parameter std 3 % and worst position std 9 % above theirs.
RUN_CANDIDATES = 1000


def plan_chain_poses(
    nominal: ChainSet, poses: int, noise: PoseNoise, frame: str, seed: int
) -> PlannedPoses:
    """`poses` D-optimal poses of `nominal` (module doc); a noise-free run (noise that
    cannot weight) plans for the assumed tracker."""
    weights = noise if noise.can_weight else ASSUMED_NOISE
    options = PlanOptions(
        box=PoseBox(chain_translation(nominal), DEFAULT_ROTATION), noise=weights,
        model=nominal.model, frame=frame, candidates=RUN_CANDIDATES, seed=seed,
    )  # fmt: skip
    context = planning_context(nominal, options)
    return planned_in_run(context, plan_poses(context, poses))


def planned_arrays(plan: PlannedPoses) -> tuple[Array, Array]:
    """The plan's poses p (K, 3) [m], R (K, 3, 3), base frame."""
    return plan.positions, quat_to_matrix(plan.quaternions)


def calibration_poses(
    nominal: ChainSet,
    given: PlannedPoses | None,
    choice: str,
    count: int,
    noise: PoseNoise,
    frame: str,
    seed: int,
) -> PlannedPoses | None:
    """A run's calibration poses: the plan `given`, else by `choice` ("planned":
    plan_chain_poses of `count` poses; "random": None, bench.measure.campaign draws them)."""
    if given is not None:
        if len(given) != count:
            raise InputError(f"{given.source}: {len(given)} poses, the run asks for {count}")
        return given
    if choice not in POSE_CHOICES:
        raise InputError(f"pose choice: expected one of {POSE_CHOICES}, got {choice!r}")
    return plan_chain_poses(nominal, count, noise, frame, seed) if choice == "planned" else None


def planned_text(plan: PlannedPoses | None, achieved: float) -> str:
    """The table's lines on the calibration poses: where they come from and, for a plan
    with figures, its predicted rms length std beside the random sets' median and the
    `achieved` rms length error [mm]; "" for random poses."""
    if plan is None:
        return ""
    line = f"Calibration poses: {plan.source}, {len(plan)} poses\n"
    figures = plan.settings.get("figures") or {}
    median = plan.settings.get("random_median") or {}
    std = figures.get("rms_parameter_std")
    if std is None:
        return line
    random = median.get("rms_parameter_std")
    beside = "" if random is None else f" (random sets' median {random * 1e3:.3g} mm)"
    return line + (
        f"predicted rms length std {std * 1e3:.3g} mm{beside}; achieved rms length error "
        f"{achieved:.3g} mm\n"
    )
