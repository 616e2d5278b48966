"""PUS chains (prismatic carriage, U joint, rod, S joint), vectorised over poses.

    d_i = p + R a_i - b_i - s_i q_i e_i,   r_i = l_i - |d_i|,   n_i = d_i / |d_i|

    dr/dx     = -[n_i, R a_i x n_i]
    dr/da_i   = -n_i^T R        dr/db_i = n_i^T
    dr/dc_k   = s_i q_i n_i . t_k   (e_i = unit(e0 + c1 t1 + c2 t2), chart at itself)
    dr/dl_i   = 1               dr/ds_i = q_i n_i . e_i   (model 60)
    dr/dq_i   = s_i n_i . e_i

theta (54) = chain by chain [a_i (3), b_i (3), c_i (2), l_i]; model 60 appends s_1..s_6.
Inverse kinematics: |w - x e|^2 = l^2 (w = p + R a - b, x = s q) has the roots
x = w.e -/+ sqrt((w.e)^2 - |w|^2 + l^2), mirror assemblies about the foot of w on the
rail; the one taken is the root nearer mid-stroke (q = 0 without a stroke).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import DesignError
from calib.mechanism.chains.interface import actuators, poses, unreachable
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rods import axis_dots, by_coordinate, rod_pose_jacobian, rod_state
from calib.mechanism.chains.tangent import chart_coordinates, from_tangent, tangent_basis
from calib.mechanism.design import N_LEGS
from calib.mechanism.ik import rotate_points

Array = NDArray[np.float64]
PUS_MODELS = (54, 60)
CHAIN = 9  # a (3), b (3), e (2), l


_NAMES_54 = tuple(
    f"{what}{i}{suffix}"
    for i in range(1, N_LEGS + 1)
    for what, suffix in zip(
        ("a", "a", "a", "b", "b", "b", "e", "e", "l_"),
        ("x", "y", "z", "x", "y", "z", "t1", "t2", ""),
        strict=True,
    )
)
_NAMES_60 = _NAMES_54 + tuple(f"s_{i}" for i in range(1, N_LEGS + 1))


@dataclass(frozen=True, eq=False)
class PusChains:
    """Six PUS chains of `design` with the parameter model 54 or 60 (with drive scales)."""

    design: PusDesign
    model: int = 54
    # The rails' chart tangents t1, t2 (6, 3) and t1, t2, e by coordinate (3, 6, 3), once.
    _tangents: tuple[Array, Array] = field(init=False, repr=False)
    _axes: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.model not in PUS_MODELS:
            raise DesignError(f"model: PUS takes 54 or 60, got {self.model!r}")
        e = self.design.rail_directions
        t1, t2 = tangent_basis(e)
        object.__setattr__(self, "_tangents", (t1, t2))
        object.__setattr__(self, "_axes", by_coordinate(t1, t2, e))

    @property
    def architecture(self) -> str:
        return "PUS"

    @property
    def platform_joints(self) -> Array:
        return self.design.platform_joints

    @property
    def stroke(self) -> tuple[float, float] | None:
        return self.design.stroke

    def _rods(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> tuple[Array, Array, Array]:
        """R a (n, 6, 3), |d| (n, 6), n = d / |d| (n, 6, 3)."""
        p_arr, R_arr = poses(p, R)
        return rod_state(self.design.platform_joints, p_arr, R_arr, self.base_side_joints(q))

    def residuals(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        out: Array = self.design.rod_lengths - self._rods(p, R, q)[1]
        return out

    def pose_jacobian(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        Ra, _, u = self._rods(p, R, q)
        return rod_pose_jacobian(Ra, u)

    def actuator_derivative(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        return self._actuator(axis_dots(self._rods(p, R, q)[2], self._axes))

    def _actuator(self, dots: Array) -> Array:
        """dr/dq (n, 6) from n . (t1, t2, e) (n, 6, 3)."""
        out: Array = self.design.scales * dots[..., 2]
        return out

    def parameter_blocks(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        q_arr = actuators(q)
        u = self._rods(p, R, q_arr)[2]
        return self._blocks(np.asarray(R, dtype=float), q_arr, u, axis_dots(u, self._axes))

    def linearisation(
        self, p: ArrayLike, R: ArrayLike, q: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        q_arr = actuators(q)
        Ra, length, u = self._rods(p, R, q_arr)
        dots = axis_dots(u, self._axes)
        return (
            self.design.rod_lengths - length,
            rod_pose_jacobian(Ra, u),
            self._actuator(dots),
            self._blocks(np.asarray(R, dtype=float), q_arr, u, dots),
        )

    def _blocks(self, R_arr: Array, q_arr: Array, u: Array, dots: Array) -> Array:
        """(n, 6, 9 or 10) in the chain's order: a_i, b_i, c_i, l_i (, s_i)."""
        out = np.empty((*q_arr.shape, CHAIN + (self.model == 60)))
        np.matmul(u, R_arr, out=out[..., 0:3])
        np.negative(out[..., 0:3], out=out[..., 0:3])
        out[..., 3:6] = u
        np.multiply((self.design.scales * q_arr)[..., None], dots[..., 0:2], out=out[..., 6:8])
        out[..., 8] = 1.0
        if self.model == 60:
            np.multiply(q_arr, dots[..., 2], out=out[..., 9])
        return out

    def inverse_kinematics(self, p: ArrayLike, R: ArrayLike, strict: bool = True) -> Array:
        p_arr, R_arr = poses(p, R)
        w = rotate_points(self.design.platform_joints, R_arr) + p_arr[:, None, :]
        w -= self.design.rail_origins
        along = np.einsum("nik,ik->ni", w, self.design.rail_directions)
        disc = along**2 - np.einsum("nik,nik->ni", w, w) + self.design.rod_lengths**2
        unreachable(
            ~(disc >= 0), "the rod is shorter than the joint's distance from the rail", strict
        )
        with np.errstate(invalid="ignore"):
            root = np.sqrt(disc)
        s = self.design.scales
        lo, hi = (along - root) / s, (along + root) / s
        mid = 0.0 if self.stroke is None else 0.5 * (self.stroke[0] + self.stroke[1])
        out: Array = np.where(np.abs(lo - mid) <= np.abs(hi - mid), lo, hi)
        return out

    def base_side_joints(self, q: ArrayLike) -> Array:
        x = self.design.scales * actuators(q)
        out: Array = self.design.rail_origins + x[..., None] * self.design.rail_directions
        return out

    def rod_lengths(self, q: ArrayLike) -> Array:
        return np.broadcast_to(self.design.rod_lengths, actuators(q).shape).copy()

    def to_theta(self) -> Array:
        return self.theta_in_chart(None)

    def theta_in_chart(self, reference: PusChains | None) -> Array:
        """theta (model,) with the rail directions in the chart centred at `reference`'s
        (None: at its own, chart coordinates exactly 0)."""
        d = self.design
        e0 = None if reference is None else reference.design.rail_directions
        c = chart_coordinates(e0, d.rail_directions, "rail_directions")
        chains = np.concatenate(
            [d.platform_joints, d.rail_origins, c, d.rod_lengths[:, None]], axis=1
        ).reshape(-1)
        return np.concatenate([chains, d.scales]) if self.model == 60 else chains

    def with_theta(self, theta: ArrayLike) -> PusChains:
        t = np.asarray(theta, dtype=float)
        if t.shape != (self.model,):
            raise ValueError(f"theta: expected shape ({self.model},), got {t.shape}")
        blocks = t[: N_LEGS * CHAIN].reshape(N_LEGS, CHAIN)
        d = self.design
        e = from_tangent(d.rail_directions, blocks[:, 6:8], self._tangents)
        scales = t[N_LEGS * CHAIN :] if self.model == 60 else d.scales
        return PusChains(
            PusDesign(blocks[:, 3:6], e, blocks[:, 8], blocks[:, :3], scales, d.stroke), self.model
        )

    def parameter_names(self) -> tuple[str, ...]:
        return _NAMES_60 if self.model == 60 else _NAMES_54

    def chain_indices(self, leg: int) -> NDArray[np.intp]:
        idx = list(range(CHAIN * leg, CHAIN * leg + CHAIN))
        if self.model == 60:
            idx.append(N_LEGS * CHAIN + leg)
        return np.array(idx, dtype=np.intp)
