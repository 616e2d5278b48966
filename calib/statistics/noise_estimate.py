"""`--noise estimate`: the tracker and encoder sigmas from the residuals themselves.

Users rarely know their tracker's accuracy on their machine. The residual covariance is a
sum of components (the observation model's cofactors: for poses position, orientation,
encoder, calib.estimation.problem; for points point and encoder), so the sigmas are
variance components, estimated by REML (calib.statistics.variance) at the GLS solution; the GLS is
re-solved with the new weights until the sigmas settle (a few rounds: the weights change
the solution only to second order).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.core import solve
from calib.estimation.observation import ObservationModel
from calib.estimation.paper import SolverOptions
from calib.estimation.pose_model import PoseObservations
from calib.mechanism.design import Design, Model
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.variance import VarianceComponents, estimate_components

Array = NDArray[np.float64]
# Where the iteration starts: any positive figures of the right order (REML only needs
# every component positive to be able to move it).
START = PoseNoise(sigma_position=10e-6, sigma_rotation=50e-6, sigma_encoder=1e-6)
MAX_ROUNDS = 10
RELATIVE_TOLERANCE = 1e-4
COMPONENTS: tuple[str, ...] = ("tracker position", "tracker orientation", "encoder")
UNITS: tuple[tuple[str, float], ...] = (("um", 1e6), ("urad", 1e6), ("um", 1e6))


N = TypeVar("N")


@dataclass(frozen=True, eq=False)
class ComponentEstimate(Generic[N]):
    """The estimated noise N and its REML components (sigma, std_error, estimable), with
    the components' names and (unit, factor) for the description."""

    noise: N
    components: VarianceComponents
    rounds: int
    names: tuple[str, ...]
    units: tuple[tuple[str, float], ...]

    def describe(self) -> str:
        """e.g. 'noise estimated from the residuals: tracker position 48.2 +- 1.1 um, ...'."""
        parts = []
        c = self.components
        for k, (name, (unit, f)) in enumerate(zip(self.names, self.units, strict=True)):
            if c.estimable[k] and c.std_error[k] > 0.5 * c.sigma[k]:
                # The variance is near 0 against its error: only an upper bound is known.
                bound = float(np.sqrt(c.variance[k] + 2.0 * c.variance_std[k]))
                parts.append(f"{name} below {bound * f:.3g} {unit} (not well determined)")
            elif c.estimable[k]:
                parts.append(f"{name} {c.sigma[k] * f:.3g} +- {c.std_error[k] * f:.2g} {unit}")
            else:
                parts.append(f"{name} {c.sigma[k] * f:.3g} {unit} (not estimable, held)")
        return "noise estimated from the residuals (REML variance components): " + ", ".join(parts)


@dataclass(frozen=True, eq=False, init=False)
class NoiseEstimate(ComponentEstimate[PoseNoise]):
    """The estimated pose noise (tracker position, orientation, encoder)."""

    def __init__(self, noise: PoseNoise, components: VarianceComponents, rounds: int) -> None:
        super().__init__(noise, components, rounds, COMPONENTS, UNITS)


def estimate_noise(
    nominal: Design,
    measurements: Measurements,
    model: Model,
    frame: str,
    start: PoseNoise = START,
    options: SolverOptions | None = None,
) -> NoiseEstimate:
    """Alternate GLS and REML until the sigmas change by < RELATIVE_TOLERANCE."""
    obs = PoseObservations(nominal, measurements, model, start, tracker=frame == "tracker")
    sigma = np.array([start.sigma_position, start.sigma_rotation, start.sigma_encoder])
    noise, components, rounds = estimate_model_noise(obs, sigma, options)
    return NoiseEstimate(noise, components, rounds)


def estimate_model_noise(
    obs: ObservationModel[Any, N], sigma: Array, options: SolverOptions | None = None
) -> tuple[N, VarianceComponents, int]:
    """alternate() on any observation model: GLS (the one core) from the model's start
    with each noise in turn, REML of its cofactors at the solution; `obs.noise` is the
    start, `sigma` (k,) its component sigmas."""
    opts = options or SolverOptions()

    def fitted(noise: N) -> tuple[Array, Array, Array]:
        weighted = obs.with_noise(noise)
        lin = solve(weighted, opts).lin
        U = weighted.gauge_basis()
        J = lin.jacobian if U is None else lin.jacobian @ U
        return lin.residuals, J, weighted.cofactors(lin)

    return alternate(fitted, obs.noise_from_sigmas, obs.noise, sigma)


def alternate(
    fitted: Callable[[N], tuple[Array, Array, Array]],
    weighting: Callable[[Array], N],
    start: N,
    sigma: Array,
) -> tuple[N, VarianceComponents, int]:
    """GLS and REML in turn, for any instrument, until the sigmas change by less than
    RELATIVE_TOLERANCE (at most MAX_ROUNDS rounds).

    Args:
        fitted: the GLS solution's residuals (n, d), Jacobian (n, d, p) over the free
            directions and cofactors (k, n, d, d) of the k components, weighted by a noise.
        weighting: the noise of the component sigmas (k,).
        start: the first noise; sigma (k,): its component sigmas.
    Returns the noise, the REML components and the rounds taken.
    """
    noise, sigma2 = start, sigma**2
    for rounds in range(1, MAX_ROUNDS + 1):
        residuals, J, Q = fitted(noise)
        components = estimate_components(residuals, J, Q, sigma2)
        change = np.abs(components.variance - sigma2) / np.maximum(components.variance, 1e-300)
        sigma2 = components.variance
        noise = weighting(np.sqrt(sigma2))
        if np.all(change[components.estimable] <= RELATIVE_TOLERANCE) or rounds == MAX_ROUNDS:
            return noise, components, rounds
    raise CalibError("noise estimate: MAX_ROUNDS must be at least 1")
