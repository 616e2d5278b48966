"""The observation model of a point tracker: reflector positions from the legs (forward problem).

A laser tracker measures 3D positions, not poses, so the inverse-kinematic residual has
no pose to start from. Instead each pose is the forward kinematics of its encoder
readings, `x_j = FK(q_j; theta)`, and target k is predicted at

    y_jk = R_tb (p_j + R_j c_k) + p_tb                                  (3,) [m]

Unknowns: theta (model), base_in_tracker (rho, omega: p_tb += rho, R_tb <- exp(omega) R_tb,
tracker axes) unless the points are in the base frame, and the targets c_k (3m).
Sensitivities, with the pose increment (dp, dphi), R <- exp(dphi) R:

    dx/dtheta = J_x^-1 dr/dtheta       (implicit function theorem on |l(x, theta)| = L0 + s q)
    dy/dx     = R_tb [I, -[R c_k]x]    dy/dc_k = R_tb R_j
    dy/drho   = I                      dy/domega = -[y - p_tb]x

Noise: per coordinate sigma_point + distance_coefficient * |y| (range from the tracker),
and the encoders through the pose, `dy/dq = dy/dx J_x^-1 diag(s)`, which correlates the
targets of one pose: C_j (3m, 3m) = diag(sigma_jk^2) + sigma_q^2 G G^T.

PointObservations is this problem for the one estimation core (calib.estimation.observation).
Gauge: the Kabsch conditions on a_i and b_i (DESIGN.md); targets move with the platform
frame, the tracker with the base frame (in the base frame only the platform's six
directions). Start without a guess from the user: the poses by nominal forward
kinematics, the targets from the geometry JSON's nominal `targets`, then
`base_in_tracker` and the targets by alternating a Kabsch fit of the predicted to the
measured points (the frame) with the linear least-squares targets given the frame.

Minimum poses: each pose gives 3m equations for P - g identifiable unknowns (P =
model + 6 + 3m in the tracker frame, g = 12 gauge directions; model + 3m and g = 6 in the
base frame), so at least ceil((P - g) / (3m)) distinct poses. The orientation of each
pose comes from the legs, not from the targets, so even one target, or collinear
targets, determine the parameters given enough poses.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Self

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError
from calib.estimation.gauge import (
    allowed_directions,
    design_in_gauge,
    gauge_transforms,
    poses_in_gauge,
)
from calib.estimation.observation import Linearised
from calib.estimation.point_forward import (
    PointLinearisation,
    n_unknowns,
    point_linearise,
)
from calib.estimation.point_instrument import (
    PointInstrument,
    frame_of_points,
    instrument_names,
    leg_space_errors,
    minimum_poses_of,
    start_frame_and_targets,
    stepped_instrument,
)
from calib.files.textfile import csv_line
from calib.mechanism.design import Design, Model, check_model, parameter_names
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Transform
from calib.observations.plausibility import check_point_misfit
from calib.observations.points import PointMeasurements, PointNoise
from calib.statistics.leg_trends import leg_trend_messages

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PointEstimate:
    """Geometry, base_in_tracker (None in the base frame) and targets (m, 3) [m]."""

    design: Design
    base_in_tracker: Transform | None
    targets: Array


def update_point_estimate(e: PointEstimate, model: Model, step: Array) -> PointEstimate:
    """The estimate after an increment (P,) in the module docstring's parametrisation."""
    design = e.design.with_theta(e.design.to_theta(model) + step[:model])
    return PointEstimate(design, *stepped_instrument(e.base_in_tracker, e.targets, step[model:]))


def minimum_point_poses(model: Model, n_targets: int, frame: str, extra: int = 0) -> int:
    """Distinct poses needed for `n_targets` targets (module docstring), `extra` more per leg."""
    check_model(model)
    return minimum_poses_of(model, n_targets, frame, extra)


def point_names(model: Model, n_targets: int, tracker: bool) -> tuple[str, ...]:
    """Unknown names: theta's, tb_p*, tb_r*, then c1x ... cmz."""
    return parameter_names(model) + instrument_names(n_targets, tracker)


def gauge_basis(nominal: Design, model: Model, k: int, tracker: bool) -> Array:
    """(P, p) the steps that keep the gauge of `nominal` (module docstring)."""
    extra = n_unknowns(model, k, tracker) - model
    return allowed_directions(nominal, model, extra, base=tracker)


@dataclass(frozen=True, eq=False)
class PointObservations(PointInstrument):
    """Reflector points of one campaign (calib.estimation.observation.ObservationModel;
    the instrument's methods: calib.estimation.point_instrument).

    `targets` (m, 3) [m]: the nominal targets the start begins from; `tracker`: the points
    are in the tracker's frame (base_in_tracker among the unknowns), else the base frame.
    """

    reference: Design
    measurements: PointMeasurements
    model: Model
    noise: PointNoise
    targets: Array
    tracker: bool = True
    source: str = "point measurements"
    what: str = "point measurements"
    poses: tuple[Array, Array] | None = None  # warm start (n, 3), (n, 3, 3) of the FK
    leg_offset: Array | None = None  # (n, 6) [m] added to the legs (point_linearise)

    @property
    def names(self) -> tuple[str, ...]:
        return point_names(self.model, self.measurements.n_targets, self.tracker)

    def linearise(
        self, estimate: PointEstimate, previous: Linearised | None = None
    ) -> PointLinearisation:
        warm = self.poses
        if isinstance(previous, PointLinearisation):
            warm = (previous.positions, previous.rotations)
        return point_linearise(
            estimate.design, estimate.targets, estimate.base_in_tracker, self.measurements,
            self.model, self.noise, warm, self.leg_offset,
        )  # fmt: skip

    def update(self, estimate: PointEstimate, step: Array) -> PointEstimate:
        return update_point_estimate(estimate, self.model, step)

    @cached_property
    def _basis(self) -> Array:
        return gauge_basis(self.reference, self.model, self.measurements.n_targets, self.tracker)

    def gauge_basis(self) -> Array:
        return self._basis

    def regauge(
        self, estimate: PointEstimate, previous: Linearised | None = None
    ) -> tuple[PointEstimate, PointLinearisation]:
        G, H = gauge_transforms(estimate.design, self.reference)
        tb = estimate.base_in_tracker
        if tb is None:
            G = Transform.identity()
        moved = PointEstimate(
            design_in_gauge(estimate.design, G, H),
            None if tb is None else tb.compose(G.inverse()),
            H.apply(estimate.targets),
        )
        if not isinstance(previous, PointLinearisation):
            return moved, self.linearise(moved)
        # The gauge change moves every pose by (G, H): a warm start for the forward kinematics.
        warm = poses_in_gauge(previous.positions, previous.rotations, G, H)
        return moved, point_linearise(
            moved.design, moved.targets, moved.base_in_tracker, self.measurements, self.model,
            self.noise, warm, self.leg_offset,
        )  # fmt: skip

    def start(self) -> PointEstimate:
        """Nominal geometry, and the frame and targets by alternating Kabsch and least
        squares; InputError when it does not come near the measured points."""
        start = self._start()
        lin = self.linearise(start)
        frame = "tracker" if self.tracker else "base"
        what = "the nominal design"
        check_point_misfit(self.reference, lin.residuals, frame, self.source, what, " at the start")
        return start

    def _poses(self) -> tuple[Array, Array]:
        """(n, 3), (n, 3, 3): forward kinematics of the reference at the encoder readings
        (IdentifiabilityError naming the first line where it fails)."""
        fk = forward_kinematics(self.reference, self.measurements.encoders)
        if not np.all(fk.ok):
            row = int(np.flatnonzero(~fk.ok)[0])
            raise IdentifiabilityError(
                f"{self.source}: line {csv_line(row)}: forward kinematics of the geometry "
                "fails (wrong encoder units or columns?)"
            )
        return fk.positions, fk.rotations

    def _start(self) -> PointEstimate:
        nominal, m = self.reference, self.measurements
        if not self.tracker:
            return PointEstimate(nominal, None, self.targets.copy())
        p, R = self._poses()
        scale = float(np.max(np.abs(nominal.platform_joints)))
        tb, c = start_frame_and_targets(p, R, self.targets, m.points, scale)
        return PointEstimate(nominal, tb, c)

    def held_out_start(self) -> PointEstimate:
        """The reference and the targets and, in the tracker frame, base_in_tracker by a
        Kabsch fit of the points forward kinematics predicts to the measured ones
        (InputError when they miss them: another unit or frame)."""
        design, m, targets = self.reference, self.measurements, self.targets
        if not self.tracker:
            return PointEstimate(design, None, targets)
        p, R = self._poses()
        start = PointEstimate(design, frame_of_points(p, R, targets, m.points), targets)
        at_start = self.linearise(start).residuals
        check_point_misfit(
            design, at_start, "tracker", self.source, "the geometry", " at the start"
        )
        return start

    def subset(self, rows: NDArray[np.intp]) -> Self:
        return dataclasses.replace(self, measurements=self.measurements.subset(rows))

    def trends(self, estimate: PointEstimate, alpha: float) -> tuple[str, ...]:
        """The per-leg trend test on leg-space residuals: each pose's points explained by
        leg length errors e_j (6,) [m] (r_j ~ B_j e_j, B_j = dy/dx J_x^-1, GLS per pose,
        covariance (B^T C^-1 B)^-1), sign as the pose data's leg residual. Needs every
        pose's B_j of full rank (three targets not on one line); otherwise none."""
        if not self.trend_test():
            return ()
        lin = self.linearise(estimate)
        found = leg_space_errors(lin, estimate.design.leg_scales)
        if found is None:
            return ()
        q = self.measurements.encoders
        return leg_trend_messages(found[0], q, found[1], self.model, alpha)
