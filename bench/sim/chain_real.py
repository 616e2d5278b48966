"""The "real" PUS or RSS machine: a nominal design and the hidden truth drawn from a seed.

As bench.sim.real for UPS: every parameter of every chain carries a seeded normal error,
drawn once in theta's order (calib.mechanism.chains; unit vectors by their chart
coordinates around the nominal's, i.e. small rotations in rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bench.sim.real import MAX_SCALE_SIGMA, PointTargets
from calib.errors import InputError
from calib.files.fields import require_nonnegative
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.frames import Frames

Array = NDArray[np.float64]
Chains = PusChains | RssChains


@dataclass(frozen=True)
class ChainErrors:
    """Manufacturing errors of a PUS or RSS machine (normal, independent per parameter).

    Attributes:
        joint_sigma: std of each joint-centre coordinate a_i, b_i [m].
        direction_sigma: std of each rail direction or motor axis tilt, per tangent axis [rad].
        length_sigma: std of each rod and crank length [m].
        angle_sigma: std of each crank offset phi0_i [rad].
        scale_sigma: std of each PUS drive scale error s_i - 1 [-] (<= MAX_SCALE_SIGMA).
    """

    joint_sigma: float = 1e-3
    direction_sigma: float = 1e-3
    length_sigma: float = 1e-3
    angle_sigma: float = 1e-3
    scale_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "joint_sigma",
            "direction_sigma",
            "length_sigma",
            "angle_sigma",
            "scale_sigma",
        ):
            require_nonnegative("ChainErrors", name, getattr(self, name))
        if self.scale_sigma > MAX_SCALE_SIGMA:
            raise InputError(
                f"ChainErrors.scale_sigma: at most {MAX_SCALE_SIGMA:g}, got {self.scale_sigma!r}"
            )

    def sigmas(self, chains: Chains) -> Array:
        """The std (model,) of each parameter of `chains`, by its name."""
        by_kind = {
            "a": self.joint_sigma,
            "b": self.joint_sigma,
            "e": self.direction_sigma,
            "w": self.direction_sigma,
            "l": self.length_sigma,
            "r": self.length_sigma,
            "p": self.angle_sigma,
            "s": self.scale_sigma,
        }
        return np.array([by_kind[name[0]] for name in chains.parameter_names()])

    def draw(self, nominal: Chains, rng: np.random.Generator) -> Chains:
        """The true chains: nominal theta plus one normal draw (model,) in theta's order."""
        theta = nominal.to_theta()
        return nominal.with_theta(theta + rng.normal(0.0, 1.0, theta.shape) * self.sigmas(nominal))


@dataclass(frozen=True, eq=False)
class ChainPlatform:
    """A PUS or RSS machine as built: what the controller believes and the hidden truth.

    Attributes:
        nominal: the chains the controller believes (PUS with model 60 carries scales).
        true: the chains the simulation is built from.
        seed: seed of the draw (None when `true` was given directly).
        errors: the error model of the draw (None when `true` was given directly).
        frames: the true measuring frames when the tracker measures in its own frame;
            None: the base frame.
        targets: a point tracker's reflectors (true and nominal), None without one.
    """

    nominal: Chains
    true: Chains
    seed: int | None = None
    errors: ChainErrors | None = None
    frames: Frames | None = None
    targets: PointTargets | None = None

    @classmethod
    def from_seed(
        cls,
        nominal: Chains,
        seed: int,
        errors: ChainErrors | None = None,
        frames: Frames | None = None,
        targets: PointTargets | None = None,
    ) -> ChainPlatform:
        """Draw the true chains from `seed` with `errors` (default ChainErrors())."""
        model = ChainErrors() if errors is None else errors
        true = model.draw(nominal, np.random.default_rng(seed))
        return cls(nominal, true, seed, model, frames, targets)

    @classmethod
    def perfect(cls, chains: Chains) -> ChainPlatform:
        """A machine built exactly to its design."""
        return cls(chains, chains)
