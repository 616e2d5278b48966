"""The rules every bench experiment (`bench run`, `bench sweep`) applies alike.

Poses: one more than the identification needs (calib: the per-chain parameter count of
a pose tracker, 6/7/8 for models 36/42/48; ceil((P - gauge) / (3 m)) for a point tracker
with m reflectors), so that the residuals keep degrees of freedom for the model-adequacy
test and the a-posteriori variance factor. Hence at least 7, 8, 9 poses with a pose
tracker.

Hidden errors: only those the model identifies (leg offsets: models 42 and 48; leg
scales: model 48). An error the model cannot absorb turns the comparison with the truth
and with the Cramer-Rao bound into a measure of that model error.

Size: at most MAX_POSES poses per set (calibration or validation, per run or per sweep
scene) and MAX_TRIALS trials per sweep, refused up front with the number: each pose is a
MuJoCo settle and a row of every array, each trial a journal line, so a count beyond
these (a typo, 10^9) would run out of memory or time before saying anything.

Noise: a tracker or encoder sigma above 5 % of the platform radius, or an orientation
sigma above 0.1 rad, is refused up front naming the option (a unit mistake, or noise at
which the identification fails with a message about data the user never wrote).
"""

from __future__ import annotations

import numpy as np

from calib.errors import InputError
from calib.estimation.point_problem import minimum_point_poses
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design, Model, chain_size

AnyDesign = Design | PusDesign | RssDesign

# Plausible noise: a sigma above this fraction of the platform radius (15 mm on the
# reference design, 300 times a poor laser tracker's) is a unit mistake, not a tracker.
MAX_NOISE_FRACTION = 0.05
MAX_ROTATION_NOISE = 0.1  # [rad]

MAX_POSES = 100_000
MAX_TRIALS = 200_000

RULE = (
    "at least one pose more than the identification needs: 7, 8, 9 for models 36, 42, 48 "
    "(a point tracker: more, by the reflectors)"
)


def minimum_poses(
    model: Model, tracker: str = "pose", targets: int = 1, frame: str = "base"
) -> int:
    """Calibration poses a bench experiment needs (module docstring)."""
    need = chain_size(model)
    if tracker == "points":
        need = max(need, minimum_point_poses(model, targets, frame))
    return need + 1


def check_pose_count(option: str, count: int) -> None:
    """Refuse more than MAX_POSES poses (module docstring), naming `option`."""
    if count > MAX_POSES:
        raise InputError(
            f"{option}: {count} poses is more than the {MAX_POSES} a bench experiment "
            "simulates per set"
        )


def check_trial_count(option: str, count: int) -> None:
    """Refuse more than MAX_TRIALS trials in one sweep (module docstring), naming `option`."""
    if count > MAX_TRIALS:
        raise InputError(
            f"{option}: {count} trials in all is more than the {MAX_TRIALS} a sweep runs"
        )


def check_hidden_errors(model: int, offset_sigma: float, scale_sigma: float) -> None:
    """Refuse hidden leg-offset or leg-scale errors the model cannot identify (one line,
    naming the option and the models that can)."""
    if model == 36 and offset_sigma > 0:
        raise InputError(
            "--offset-error: the 36-parameter model cannot absorb leg-offset errors; use "
            "--model 42 or 48"
        )
    if model != 48 and scale_sigma > 0:
        raise InputError(
            f"--scale-error: the {model}-parameter model cannot absorb leg-scale errors; use "
            "--model 48"
        )


def platform_radius(design: AnyDesign) -> float:
    """The largest distance of a platform joint from the platform's centre line [m]."""
    a = design.platform_joints
    return float(np.max(np.linalg.norm(a[:, :2] - a[:, :2].mean(axis=0), axis=1)))


def check_plausible_noise(option: str, sigma: float, design: AnyDesign) -> None:
    """Refuse a length sigma [m] above MAX_NOISE_FRACTION of the platform radius, before
    any work: no tracker or encoder is that poor, so it is a unit mistake (mm or um for
    m) or a typo, and the experiment would only fail later with a message about data."""
    radius = platform_radius(design)
    bound = MAX_NOISE_FRACTION * radius
    if sigma > bound:
        raise InputError(
            f"{option}: {sigma:g} m is implausible noise; at most {bound:g} m "
            f"({MAX_NOISE_FRACTION:.0%} of the platform radius {radius:g} m); give metres"
        )


def check_plausible_rotation(option: str, sigma: float) -> None:
    """Refuse an orientation sigma [rad] above MAX_ROTATION_NOISE (a unit mistake)."""
    if sigma > MAX_ROTATION_NOISE:
        raise InputError(
            f"{option}: {sigma:g} rad is implausible noise; at most {MAX_ROTATION_NOISE:g} rad "
            "(about 6 degrees); give radians"
        )
