"""UPS chains (U joint, prismatic leg, S joint): calib.mechanism.ik behind the interface.

The numbers are ik's: residual `L0_i + s_i q_i - |l_i|`, pose derivative `-J_x`, blocks
(a_i, b_i[, L0_i[, s_i]]) and theta in the paper's order (calib.mechanism.design).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.mechanism import design as ups
from calib.mechanism import ik
from calib.mechanism.chains.interface import actuators, poses

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class UpsChains:
    """Six UPS legs of `design` with the parameter model 36, 42 or 48."""

    design: ups.Design
    model: ups.Model = 36

    def __post_init__(self) -> None:
        ups.check_model(self.model)

    @property
    def architecture(self) -> str:
        return "UPS"

    @property
    def platform_joints(self) -> Array:
        return self.design.platform_joints

    @property
    def stroke(self) -> tuple[float, float] | None:
        return self.design.stroke

    def residuals(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        return ik.residuals(self.design, *poses(p, R), actuators(q))

    def pose_jacobian(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        out: Array = -ik.inverse_jacobian(self.design, *poses(p, R))
        return out

    def actuator_derivative(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        return np.broadcast_to(self.design.leg_scales, actuators(q).shape).copy()

    def parameter_blocks(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        return ik.residual_jacobian_blocks(self.design, *poses(p, R), self.model, actuators(q))

    def linearisation(
        self, p: ArrayLike, R: ArrayLike, q: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        return (
            self.residuals(p, R, q),
            self.pose_jacobian(p, R, q),
            self.actuator_derivative(p, R, q),
            self.parameter_blocks(p, R, q),
        )

    def inverse_kinematics(self, p: ArrayLike, R: ArrayLike, strict: bool = True) -> Array:
        return ik.inverse_kinematics(self.design, *poses(p, R))

    def base_side_joints(self, q: ArrayLike) -> Array:
        n = actuators(q).shape[0]
        return np.broadcast_to(self.design.base_joints, (n, ups.N_LEGS, 3)).copy()

    def rod_lengths(self, q: ArrayLike) -> Array:
        out: Array = self.design.leg_offsets + self.design.leg_scales * actuators(q)
        return out

    def to_theta(self) -> Array:
        return self.design.to_theta(self.model)

    def with_theta(self, theta: ArrayLike) -> UpsChains:
        t = np.asarray(theta, dtype=float)
        if t.shape != (self.model,):
            raise ValueError(f"theta: expected shape ({self.model},), got {t.shape}")
        return UpsChains(self.design.with_theta(t), self.model)

    def parameter_names(self) -> tuple[str, ...]:
        return ups.parameter_names(self.model)

    def chain_indices(self, leg: int) -> NDArray[np.intp]:
        return ups.chain_indices(leg, self.model)
