"""The identification methods selectable by name: the one registry (REGISTRY) that
`calib identify --method`, `bench run --method` and `bench sweep`'s estimators use.

Every method takes the nominal design, the measurements, the model (36, 42 or 48), the
measurement noise and the frame the poses are measured in ("base" or "tracker"); the
paper's unweighted method uses the noise only to register the frames.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from calib.estimation.alternation import identify_paper_tracker
from calib.estimation.gls import identify_gls
from calib.estimation.paper import identify_paper
from calib.estimation.result import IdentificationResult
from calib.estimation.robust import identify_robust
from calib.mechanism.design import Design, Model
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

Method = Callable[[Design, Measurements, Model, PoseNoise, str], IdentificationResult]


def _paper(
    nominal: Design, m: Measurements, model: Model, noise: PoseNoise, frame: str
) -> IdentificationResult:
    if frame == "tracker":
        return identify_paper_tracker(nominal, m, model, noise)
    return identify_paper(nominal, m, model)


def _gls(
    nominal: Design, m: Measurements, model: Model, noise: PoseNoise, frame: str
) -> IdentificationResult:
    return identify_gls(nominal, m, model, noise, frame=frame)


def _gls_robust(
    nominal: Design, m: Measurements, model: Model, noise: PoseNoise, frame: str
) -> IdentificationResult:
    return identify_robust(nominal, m, model, noise, frame=frame)


@dataclass(frozen=True)
class MethodInfo:
    """One entry of the registry.

    Attributes:
        identify: the pose-measurement estimator (Method).
        points: also takes point measurements (calib.estimation.point_procedure identifies them).
        description: one line for a command's --help.
    """

    identify: Method
    points: bool
    description: str


# The one registry of methods: calib's command line, `bench run` and `bench sweep` take
# their names, help and what they apply to from here.
REGISTRY: dict[str, MethodInfo] = {
    "gls": MethodInfo(_gls, True, "generalised least squares, the efficient estimator"),
    "gls-robust": MethodInfo(
        _gls_robust, True, "gls that rejects poses standing out from the others"
    ),
    "paper": MethodInfo(_paper, False, "the paper's per-chain iterative least squares"),
}
METHODS: dict[str, Method] = {name: info.identify for name, info in REGISTRY.items()}
# The methods that take point measurements (a laser tracker's reflectors).
POINT_METHODS: tuple[str, ...] = tuple(name for name, info in REGISTRY.items() if info.points)


def methods_for(tracker: str) -> tuple[str, ...]:
    """The method names that apply to a "pose" or a "points" tracker, sorted."""
    return tuple(sorted(POINT_METHODS if tracker == "points" else METHODS))


def describe_methods() -> str:
    """'name: description; ...' of every method (for --help)."""
    return "; ".join(f"{name}: {info.description}" for name, info in sorted(REGISTRY.items()))


# The efficient estimator (it attains the Cramer-Rao bound); "paper" is the paper's method.
DEFAULT_METHOD = "gls"
# What `calib identify` weights by when neither options nor metadata give the noise:
# a laser tracker of the class the bench simulates by default (bench.sim.sensors.TrackerModel).
# parameter_std is then scaled by the a-posteriori variance factor (calib.estimation.procedure).
ASSUMED_NOISE = PoseNoise(sigma_position=10e-6, sigma_rotation=50e-6, sigma_encoder=0.0)
