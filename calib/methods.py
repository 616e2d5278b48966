"""The identification methods selectable by name (the command line's `--method`).

Every method takes the nominal design, the measurements, the model (36, 42 or 48), the
measurement noise and the frame the poses are measured in ("base" or "tracker"); the
paper's unweighted method uses the noise only to register the frames.
"""

from __future__ import annotations

from collections.abc import Callable

from calib.alternation import identify_paper_tracker
from calib.geometry import Design, Model
from calib.gls import identify_gls
from calib.identify import identify_paper
from calib.measurements import Measurements
from calib.noise import PoseNoise
from calib.result import IdentificationResult
from calib.robust import identify_robust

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


METHODS: dict[str, Method] = {
    "gls": _gls,
    "gls-robust": _gls_robust,
    "paper": _paper,
}
# The efficient estimator (it attains the Cramer-Rao bound); "paper" is the paper's method.
DEFAULT_METHOD = "gls"
# What `calib identify` weights by when neither options nor metadata give the noise:
# a laser tracker of the class the bench simulates by default (bench.sim.sensors.TrackerModel).
# parameter_std is then scaled by the a-posteriori variance factor (calib.procedure).
ASSUMED_NOISE = PoseNoise(sigma_position=10e-6, sigma_rotation=50e-6, sigma_encoder=0.0)
