"""The "real" platform: a nominal design and the hidden true design drawn from a seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.geometry import N_LEGS, Design
from mjcf.checks import require_nonnegative


@dataclass(frozen=True)
class HiddenErrors:
    """Manufacturing errors of the real machine (normal, independent per coordinate).

    Attributes:
        joint_sigma: std of each joint-centre coordinate a_i, b_i [m].
        offset_sigma: std of each leg offset L0_i [m].
    """

    joint_sigma: float = 1e-3
    offset_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ("joint_sigma", "offset_sigma"):
            require_nonnegative("HiddenErrors", name, getattr(self, name))

    def draw(self, nominal: Design, rng: np.random.Generator) -> Design:
        """A true design: nominal plus errors (a (6, 3), b (6, 3), L0 (6,) drawn in order)."""
        da = rng.normal(0.0, self.joint_sigma, (N_LEGS, 3))
        db = rng.normal(0.0, self.joint_sigma, (N_LEGS, 3))
        dL0 = rng.normal(0.0, self.offset_sigma, N_LEGS)
        return Design(
            nominal.base_joints + db,
            nominal.platform_joints + da,
            nominal.leg_offsets + dL0,
            nominal.stroke,
        )


@dataclass(frozen=True, eq=False)
class RealPlatform:
    """A machine as built: the nominal design and its hidden truth (only the bench sees it).

    Attributes:
        nominal: the design the controller believes.
        true: the design the simulation is built from.
        seed: seed of the draw (None when `true` was given directly).
        errors: the error model of the draw (None when `true` was given directly).
    """

    nominal: Design
    true: Design
    seed: int | None = None
    errors: HiddenErrors | None = None

    @classmethod
    def from_seed(
        cls, nominal: Design, seed: int, errors: HiddenErrors | None = None
    ) -> RealPlatform:
        """Draw the true design from `seed` with `errors` (default HiddenErrors())."""
        model = HiddenErrors() if errors is None else errors
        true = model.draw(nominal, np.random.default_rng(seed))
        return cls(nominal, true, seed, model)

    @classmethod
    def perfect(cls, design: Design) -> RealPlatform:
        """A machine built exactly to its design."""
        return cls(design, design)
