"""What a point tracker's observation model is, whatever kinematics predicts its poses.

calib.estimation.point_problem (UPS legs) and calib.estimation.chain_points (any chain
kind) differ only in the geometry and its forward kinematics; the instrument is one:
unknowns after theta (base_in_tracker in the tracker frame, the targets), the start of
the frame and the targets (alternating Kabsch and least squares), the noise components
(points, encoders through dy/dq), the minimum poses, the held-out record, the result's
fields and the leg-space residuals of the trend test. `PointInstrument` holds them for
both models, the functions below are their steps.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError
from calib.estimation.gauge import kabsch
from calib.estimation.geometry_share import GeometryShare
from calib.estimation.held_out import PointRegistration
from calib.estimation.observation import Linearised
from calib.estimation.point_forward import N_TRACKER, PointLinearisation, n_unknowns
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.frames import Frames, Transform, check_frame
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.plausibility import check_point_misfit
from calib.observations.points import PointMeasurements, PointNoise

Array = NDArray[np.float64]
# Start rounds of Kabsch and least-squares targets (they converge in a few).
START_ROUNDS = 20


class PointData(Protocol):
    """The fields a point model holds: the campaign, its noise, the nominal targets
    (m, 3) [m], the frame (`tracker`), the data's name and theta's size."""

    @property
    def measurements(self) -> PointMeasurements: ...
    @property
    def noise(self) -> PointNoise: ...
    @property
    def targets(self) -> Array: ...
    @property
    def tracker(self) -> bool: ...
    @property
    def source(self) -> str: ...
    @property
    def model(self) -> int: ...


class PointState(Protocol):
    """An estimate of a point model: its geometry, base_in_tracker (None: base frame) and
    the targets (m, 3) [m]."""

    @property
    def design(self) -> Design | PusDesign | RssDesign: ...
    @property
    def base_in_tracker(self) -> Transform | None: ...
    @property
    def targets(self) -> Array: ...


D = TypeVar("D", bound=PointData)


class PointInstrument:
    """The instrument's methods of a point observation model (module docstring)."""

    def __len__(self: PointData) -> int:
        return len(self.measurements)

    @property
    def instrument_unknowns(self: PointData) -> int:
        return n_unknowns(self.model, self.measurements.n_targets, self.tracker) - self.model

    def frame_columns(self: PointData) -> slice | None:
        return slice(self.model, self.model + N_TRACKER) if self.tracker else None

    def check_held_out(self: PointData, estimate: PointState, lin: Linearised) -> None:
        """Points in another unit or frame than the geometry's (InputError)."""
        frame = "tracker" if self.tracker else "base"
        check_point_misfit(estimate.design, lin.residuals, frame, self.source, "the geometry")

    def held_out(
        self, estimate: PointState, lin: Linearised, iterations: int, share: GeometryShare
    ) -> PointRegistration:
        """The point residuals and the registered tracker (identity in the base frame)."""
        tb = estimate.base_in_tracker
        tb = Transform.identity() if tb is None else tb
        return PointRegistration(tb, iterations, lin.residuals, lin.whitened, share)

    def result_fields(self: PointData, estimate: PointState, covariance: Array) -> dict[str, Any]:
        tb, model, k = estimate.base_in_tracker, self.model, self.measurements.n_targets
        block = slice(model, model + N_TRACKER)
        return {
            "design": estimate.design,
            "frames": None if tb is None else Frames(tb, Transform.identity()),
            "frame_covariance": None if tb is None else covariance[block, block],
            "targets": estimate.targets,
            "target_std": np.sqrt(np.diag(covariance[-3 * k :, -3 * k :])).reshape(-1, 3),
        }

    def weighting_note(self: PointData) -> str:
        k = self.measurements.n_targets
        return f"point measurements: {k} target(s), weighted by {self.noise.describe()}"

    def divergence_hint(self) -> str:
        return "the data do not fit the nominal design and targets"

    def check_poses(self: PointData, extra: int = 0) -> None:
        m, frame = self.measurements, "tracker" if self.tracker else "base"
        need = minimum_poses_of(self.model, m.n_targets, frame, extra)
        distinct = np.unique(np.round(m.encoders, 12), axis=0).shape[0]
        if distinct < need:
            raise IdentifiabilityError(
                f"{self.source}: {distinct} distinct pose(s) cannot identify model "
                f"{self.model} with {m.n_targets} target(s) in the {frame} frame; measure "
                f"at least {need} distinct poses"
            )

    def with_noise(self: D, noise: PointNoise) -> D:
        return dataclasses.replace(self, noise=noise)  # type: ignore[type-var]

    def cofactors(self, lin: Linearised) -> Array:
        """(2, n, 3m, 3m) the point and encoder cofactors."""
        if not isinstance(lin, PointLinearisation):
            raise CalibError("point cofactors: not a point linearisation")
        G = lin.encoder_lever
        Q = np.empty((2, *G.shape[:2], G.shape[1]))
        Q[0] = np.eye(G.shape[1])[None]
        Q[1] = G @ np.swapaxes(G, -1, -2)
        return Q

    def noise_from_sigmas(self, sigma: Array) -> PointNoise:
        return PointNoise(float(sigma[0]), 0.0, float(sigma[1]))

    def trend_test(self: PointData) -> bool:
        """Three poses and three (nominal) targets off one line."""
        spread = np.linalg.svd(self.targets - self.targets.mean(axis=0), compute_uv=False)
        return (
            len(self.measurements) >= 3
            and spread.size >= 2
            and spread[1] > 1e-6 * max(spread[0], 1e-300)
        )


def minimum_poses_of(model: int, n_targets: int, frame: str, extra: int = 0) -> int:
    """Distinct poses needed for `n_targets` targets with theta of size `model`, `extra`
    unknowns more per leg: each pose gives 3m equations for the identifiable unknowns
    (calib.estimation.point_problem's docstring)."""
    check_frame(frame)
    tracker = frame == "tracker"
    identifiable = n_unknowns(model, n_targets, tracker) + 6 * extra - (12 if tracker else 6)
    return math.ceil(identifiable / (3 * n_targets))


def instrument_names(n_targets: int, tracker: bool) -> tuple[str, ...]:
    """The names after theta's: tb_p*, tb_r* (tracker frame), then c1x ... cmz."""
    names: tuple[str, ...] = ()
    if tracker:
        names = tuple(f"tb_{part}{c}" for part in "pr" for c in "xyz")
    return names + tuple(f"c{k}{c}" for k in range(1, n_targets + 1) for c in "xyz")


def stepped_instrument(
    base_in_tracker: Transform | None, targets: Array, step: Array
) -> tuple[Transform | None, Array]:
    """base_in_tracker and the targets after the instrument's part of a step (the columns
    after theta): p_tb += rho, R_tb <- exp(omega) R_tb, then c += dc."""
    tb, col = base_in_tracker, 0
    if tb is not None:
        dR = rotvec_to_matrix(step[3:6])
        tb = Transform(tb.position + step[:3], dR @ tb.rotation)
        col = N_TRACKER
    return tb, targets + step[col:].reshape(-1, 3)


def start_frame_and_targets(
    p: Array, R: Array, targets: Array, points: Array, scale: float
) -> tuple[Transform, Array]:
    """base_in_tracker and the targets (m, 3) [m] of points (n, m, 3) measured at the poses
    p (n, 3), R (n, 3, 3), from the nominal targets: a Kabsch fit of the predicted to the
    measured points (the frame) alternated with the least-squares targets given the frame,
    until the targets move by less than 1e-6 of `scale` [m] (the platform's size)."""
    c, tb = targets.copy(), Transform.identity()
    for _ in range(START_ROUNDS):
        world = np.einsum("nab,kb->nka", R, c) + p[:, None, :]
        tb = kabsch(world.reshape(-1, 3), points.reshape(-1, 3))
        # c_k = mean_j R_j^T (R_tb^T (y_jk - p_tb) - p_j): the least-squares targets.
        local = (points - tb.position) @ tb.rotation
        moved = np.einsum("nba,nkb->ka", R, local - p[:, None, :]) / len(p)
        change = float(np.abs(moved - c).max())
        c = moved
        # Gauss-Newton takes it from here: a start within 1e-6 of the radius is plenty.
        if change <= 1e-6 * scale:
            break
    return tb, c


def frame_of_points(p: Array, R: Array, targets: Array, points: Array) -> Transform:
    """base_in_tracker by a Kabsch fit of the targets (m, 3) at the poses p (n, 3),
    R (n, 3, 3) to the measured points (n, m, 3) [m]."""
    world = np.einsum("nab,kb->nka", R, targets) + p[:, None, :]
    return kabsch(world.reshape(-1, 3), points.reshape(-1, 3))


def leg_space_errors(lin: PointLinearisation, per_leg: Array) -> tuple[Array, Array] | None:
    """Each pose's points explained by six leg errors e_j (6,) (r_j ~ B_j e_j, B_j = G_j /
    per_leg with G = dy/dq the encoder lever, GLS per pose): (e (n, 6), variance (n, 6)),
    sign as the pose data's leg residual; None unless every B_j has full rank (three
    targets not on one line)."""
    B = lin.encoder_lever / per_leg[..., None, :]
    WB = np.linalg.solve(lin.cholesky, B)  # (n, 3m, 6)
    s = np.linalg.svd(WB, compute_uv=False)
    if WB.shape[1] < 6 or np.any(s[:, -1] <= 1e-8 * s[:, 0]):
        return None
    normal = np.swapaxes(WB, -1, -2) @ WB
    cov = np.linalg.inv(normal)
    e = -np.einsum("nij,nj->ni", cov, np.einsum("nki,nk->ni", WB, lin.whitened))
    return e, np.diagonal(cov, axis1=1, axis2=2)
