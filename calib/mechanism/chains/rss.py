"""RSS chains (revolute motor, crank, S joint, rod, S joint), vectorised over poses.

    g_i = cos phi u_i + sin phi v_i,  c_i = b_i + r_i g_i,  phi = q_i + phi0_i
    d_i = p + R a_i - c_i,  r_i = l_i - |d_i|,  n_i = d_i / |d_i|

    dr/dx   = -[n_i, R a_i x n_i]
    dr/da_i = -n_i^T R        dr/db_i = n_i^T
    dr/dc_k = r_i n_i . (cos phi du_i/dc_k + sin phi dv_i/dc_k)   (w_i in its chart)
    dr/dr_i = n_i . g_i       dr/dphi0_i = dr/dq_i = r_i n_i . (w_i x g_i)
    dr/dl_i = 1

with u = unit(k - (k.w) w), v = w x u. Along the chart's tangent t_k = alpha_k u + beta_k v
(dw = t_k): du = -alpha_k w - gamma beta_k v, dv = -beta_k w + gamma beta_k u, gamma =
(k.w) / |k - (k.w) w|, so that dr/dc_k = -r_i (alpha_k cos phi + beta_k sin phi) n.w -
gamma beta_k dr/dq_i. theta (66) = chain by chain [a_i, b_i, c_i (2), r_i, phi0_i, l_i].
Inverse kinematics: A cos phi + B sin phi = C (A = d0.u, B = d0.v, d0 = p + R a - b,
C = (|d0|^2 + r^2 - l^2) / (2 r)) has phi = atan2(B, A) -/+ acos(C / hypot(A, B)); the
assembly taken is the one with the smaller |wrap(phi)|, and q = wrap(phi - phi0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.errors import DesignError
from calib.mechanism.chains.interface import actuators, poses, unreachable
from calib.mechanism.chains.rods import axis_dots, by_coordinate, rod_pose_jacobian, rod_state
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.chains.tangent import chart_coordinates, from_tangent, tangent_basis
from calib.mechanism.design import N_LEGS
from calib.mechanism.ik import cross3, rotate_points, vector_norms

Array = NDArray[np.float64]
RSS_MODEL = 66
CHAIN = 11  # a (3), b (3), w (2), r, phi0, l


def wrap(angle: Array) -> Array:
    """Angles [rad] wrapped into [-pi, pi)."""
    out: Array = (angle + np.pi) % (2.0 * np.pi) - np.pi
    return out


_PARTS = ("ax", "ay", "az", "bx", "by", "bz", "wt1", "wt2", "r", "phi0", "l")
_NAMES = tuple(
    f"{n[0]}{i}{n[1:]}" if len(n) > 1 and n[0] in "abw" else f"{n}_{i}"
    for i in range(1, N_LEGS + 1)
    for n in _PARTS
)


@dataclass(frozen=True)
class CrankFrame:
    """What the kinematics of six cranks need of their axes w (6, 3), computed once.

    Attributes:
        u, v: (6, 3) the phi = 0 and phi = pi / 2 crank directions.
        tangents: (6, 2, 3) the tangent basis t_k of w (its chart,
        calib.mechanism.chains.tangent). alpha, beta: (6, 2) t_k = alpha_k u + beta_k v.
        gamma: (6,) (k.w) / |k - (k.w) w| for the crank references k.
        axes: (3, 6, 3) u, v, w by coordinate: n . u = sum_j n_j axes[j, :, 0].
    """

    u: Array
    v: Array
    tangents: Array
    alpha: Array
    beta: Array
    gamma: Array
    axes: Array


def crank_frame(w: Array, k: Array) -> CrankFrame:
    """The crank frame of unit axes w (6, 3) and crank references k (6, 3) (module doc)."""
    t = np.stack(tangent_basis(w), axis=1)  # (6, 2, 3)
    kw = np.einsum("ik,ik->i", k, w)
    m = k - kw[:, None] * w
    norm = vector_norms(m)
    u = m / norm[:, None]
    v = cross3(w, u)
    alpha, beta = np.einsum("ijk,ik->ij", t, u), np.einsum("ijk,ik->ij", t, v)
    return CrankFrame(u, v, t, alpha, beta, kw / norm, by_coordinate(u, v, w))


@dataclass(frozen=True, eq=False)
class RssChains:
    """Six RSS chains of `design`, parameter model 66."""

    design: RssDesign
    model: int = RSS_MODEL
    _frame: CrankFrame = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.model != RSS_MODEL:
            raise DesignError(f"model: RSS takes 66, got {self.model!r}")
        d = self.design
        object.__setattr__(self, "_frame", crank_frame(d.motor_axes, d.crank_references))

    @property
    def architecture(self) -> str:
        return "RSS"

    @property
    def platform_joints(self) -> Array:
        return self.design.platform_joints

    @property
    def stroke(self) -> tuple[float, float] | None:
        return self.design.stroke

    def _cranks(self, q: Array) -> tuple[Array, Array, Array]:
        """cos phi, sin phi (n, 6) and the crank directions g (n, 6, 3)."""
        phi = q + self.design.crank_offsets
        f = self._frame
        cos, sin = np.cos(phi), np.sin(phi)
        g = cos[..., None] * f.u
        g += sin[..., None] * f.v
        return cos, sin, g

    def _rods(
        self, p: ArrayLike, R: ArrayLike, q: ArrayLike
    ) -> tuple[Array, Array, Array, Array, Array]:
        """R a (n, 6, 3), |d| (n, 6), n (n, 6, 3), cos phi and sin phi (n, 6)."""
        p_arr, R_arr = poses(p, R)
        cos, sin, tips = self._cranks(actuators(q))
        tips *= self.design.crank_lengths[:, None]
        tips += self.design.motor_centres
        return (*rod_state(self.design.platform_joints, p_arr, R_arr, tips), cos, sin)

    def residuals(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        out: Array = self.design.rod_lengths - self._rods(p, R, q)[1]
        return out

    def pose_jacobian(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        Ra, _, u, _, _ = self._rods(p, R, q)
        return rod_pose_jacobian(Ra, u)

    def actuator_derivative(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        _, _, n, cos, sin = self._rods(p, R, q)
        return self._actuator(axis_dots(n, self._frame.axes), cos, sin)

    def _actuator(self, dots: Array, cos: Array, sin: Array) -> Array:
        """dr/dq (n, 6) from n . (u, v, w) (n, 6, 3): n . (w x g) = cos phi (n . v) -
        sin phi (n . u)."""
        out: Array = self.design.crank_lengths * (cos * dots[..., 1] - sin * dots[..., 0])
        return out

    def parameter_blocks(self, p: ArrayLike, R: ArrayLike, q: ArrayLike) -> Array:
        _, _, n, cos, sin = self._rods(p, R, q)
        dots = axis_dots(n, self._frame.axes)
        actuator = self._actuator(dots, cos, sin)
        return self._blocks(np.asarray(R, dtype=float), n, dots, cos, sin, actuator)

    def _blocks(
        self, R: Array, n: Array, dots: Array, cos: Array, sin: Array, actuator: Array
    ) -> Array:
        """(n, 6, 11) in the chain's order: a_i, b_i, c_i, r_i, phi0_i, l_i."""
        f, r = self._frame, self.design.crank_lengths
        out = np.empty((*cos.shape, CHAIN))
        np.matmul(n, R, out=out[..., 0:3])
        np.negative(out[..., 0:3], out=out[..., 0:3])
        out[..., 3:6] = n
        chart = cos[..., None] * f.alpha
        chart += sin[..., None] * f.beta
        chart *= (-r * dots[..., 2])[..., None]
        np.subtract(chart, (f.gamma[:, None] * f.beta) * actuator[..., None], out=out[..., 6:8])
        np.multiply(cos, dots[..., 0], out=out[..., 8])
        out[..., 8] += sin * dots[..., 1]
        out[..., 9] = actuator
        out[..., 10] = 1.0
        return out

    def linearisation(
        self, p: ArrayLike, R: ArrayLike, q: ArrayLike
    ) -> tuple[Array, Array, Array, Array]:
        Ra, length, n, cos, sin = self._rods(p, R, q)
        dots = axis_dots(n, self._frame.axes)
        actuator = self._actuator(dots, cos, sin)
        return (
            self.design.rod_lengths - length,
            rod_pose_jacobian(Ra, n),
            actuator,
            self._blocks(np.asarray(R, dtype=float), n, dots, cos, sin, actuator),
        )

    def inverse_kinematics(self, p: ArrayLike, R: ArrayLike, strict: bool = True) -> Array:
        p_arr, R_arr = poses(p, R)
        d = self.design
        d0 = rotate_points(d.platform_joints, R_arr) + p_arr[:, None, :]
        d0 -= d.motor_centres
        u, v = self._frame.u, self._frame.v
        A = np.einsum("nik,ik->ni", d0, u)
        B = np.einsum("nik,ik->ni", d0, v)
        r, rod = d.crank_lengths, d.rod_lengths
        C = (np.einsum("nik,nik->ni", d0, d0) + r**2 - rod**2) / (2.0 * r)
        rho = np.hypot(A, B)
        ratio = C / rho
        unreachable(~(np.abs(ratio) <= 1.0), "the crank and rod cannot span the distance", strict)
        with np.errstate(invalid="ignore"):
            centre, half = np.arctan2(B, A), np.arccos(ratio)
        lo, hi = wrap(centre - half), wrap(centre + half)
        phi = np.where(np.abs(lo) <= np.abs(hi), lo, hi)
        return wrap(phi - d.crank_offsets)

    def base_side_joints(self, q: ArrayLike) -> Array:
        g = self._cranks(actuators(q))[2]
        out: Array = self.design.motor_centres + self.design.crank_lengths[:, None] * g
        return out

    def rod_lengths(self, q: ArrayLike) -> Array:
        return np.broadcast_to(self.design.rod_lengths, actuators(q).shape).copy()

    def to_theta(self) -> Array:
        return self.theta_in_chart(None)

    def theta_in_chart(self, reference: RssChains | None) -> Array:
        """theta (66,) with the motor axes in the chart centred at `reference`'s
        (None: at its own, chart coordinates exactly 0)."""
        d = self.design
        w0 = None if reference is None else reference.design.motor_axes
        c = chart_coordinates(w0, d.motor_axes, "motor_axes")
        scalars = np.stack([d.crank_lengths, d.crank_offsets, d.rod_lengths], axis=1)
        out: Array = np.concatenate(
            [d.platform_joints, d.motor_centres, c, scalars], axis=1
        ).reshape(-1)
        return out

    def with_theta(self, theta: ArrayLike) -> RssChains:
        # One read-only copy of theta: the design's parameter arrays are views of it.
        t = np.array(theta, dtype=float)
        if t.shape != (self.model,):
            raise ValueError(f"theta: expected shape ({self.model},), got {t.shape}")
        t.setflags(write=False)
        blk = t.reshape(N_LEGS, CHAIN)
        tangents = self._frame.tangents
        w = from_tangent(self.design.motor_axes, blk[:, 6:8], (tangents[:, 0], tangents[:, 1]))
        w.setflags(write=False)
        design = self.design.stepped(blk[:, 3:6], w, blk[:, 8], blk[:, 9], blk[:, 10], blk[:, :3])
        return RssChains(design)

    def parameter_names(self) -> tuple[str, ...]:
        return _NAMES

    def chain_indices(self, leg: int) -> NDArray[np.intp]:
        return np.arange(CHAIN * leg, CHAIN * leg + CHAIN, dtype=np.intp)
