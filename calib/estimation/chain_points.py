"""The observation model of a point tracker on any chain kind (PUS, RSS; UPS chains too).

calib.estimation.point_problem's forward problem with the kinematics of a ChainSet: each
pose is the chains' forward kinematics of the actuator readings, target k is predicted at
`y_jk = R_tb (p_j + R_j c_k) + p_tb`, and the sensitivities follow the implicit function
theorem on the chain residuals r(x, theta, q) = 0 (calib.estimation.point_forward.
chain_point_linearise): dx/dtheta = -(dr/dx)^-1 dr/dtheta, dx/dq = -(dr/dx)^-1 diag(dr/dq),
so the actuator noise (m for PUS carriages, rad for RSS motors) enters every point of a
pose through dy/dq. Unknowns: theta (the chain set's model, unit vectors in the chart
centred at the estimate), base_in_tracker unless the points are in the base frame, the
targets (3m).

Gauge (calib.estimation.chain_gauge): in the tracker frame the Kabsch conditions on the
b_i (rail origins, motor centres) and the a_i, the tracker moving with the base frame and
the targets with the platform frame; in the base frame only the platform's six. Start: the
nominal chains, the nominal targets and, in the tracker frame, the frame and targets by
point_problem's alternation of Kabsch and least squares at the nominal's forward kinematics.

As a model that takes an additive leg length (calib.estimation.terms_model.LegLengthModel:
the thermal and backlash terms, and the procedure's tests of unmodelled ones) the chains'
length is an additive actuator offset e_i [m or rad], as for pose data of chains
(calib.estimation.chain_model): the forward kinematics closes on q + e, so
d(point residual)/de = -dy/dq. No statics: no leg forces, no compliance.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import Self

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError
from calib.estimation.chain_gauge import chain_gauge_basis, chain_gauge_transforms, chains_in_gauge
from calib.estimation.chain_model import actuator_trend_messages, drive_scale_tests
from calib.estimation.gauge import poses_in_gauge
from calib.estimation.observation import Linearised
from calib.estimation.point_forward import PointLinearisation, chain_point_linearise
from calib.estimation.point_instrument import (
    PointInstrument,
    frame_of_points,
    instrument_names,
    start_frame_and_targets,
    stepped_instrument,
)
from calib.files.textfile import csv_line
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import reported_actuator_unit
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.frames import Transform
from calib.mechanism.terms import Covariates, Load
from calib.observations.plausibility import check_point_misfit
from calib.observations.points import PointMeasurements, PointNoise

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ChainPointEstimate:
    """Chains, base_in_tracker (None in the base frame) and targets (m, 3) [m]."""

    chains: ChainSet
    base_in_tracker: Transform | None
    targets: Array

    @property
    def design(self) -> Design | PusDesign | RssDesign:
        """The chains' geometry (what the result and the held-out guards read)."""
        return self.chains.design


@dataclass(frozen=True, eq=False)
class ChainPointObservations(PointInstrument):
    """Reflector points of one campaign on the chains `reference` (module docstring;
    calib.estimation.observation.ObservationModel and validation.HeldOutModel; the
    instrument's methods: calib.estimation.point_instrument).

    `targets` (m, 3) [m]: the nominal targets the start begins from; `tracker`: the points
    are in the tracker's frame, else the base frame.
    """

    reference: ChainSet
    measurements: PointMeasurements
    noise: PointNoise
    targets: Array
    tracker: bool = True
    source: str = "point measurements"
    what: str = "point measurements"
    poses: tuple[Array, Array] | None = None  # warm start (n, 3), (n, 3, 3) of the FK

    poses_follow_lengths = True  # the poses are the forward kinematics of the actuators

    @property
    def covariates(self) -> Covariates | None:
        return self.measurements.covariates

    @property
    def model(self) -> int:
        return self.reference.model

    @property
    def names(self) -> tuple[str, ...]:
        k = self.measurements.n_targets
        return self.reference.parameter_names() + instrument_names(k, self.tracker)

    def linearise(
        self,
        estimate: ChainPointEstimate,
        previous: Linearised | None = None,
        leg_offset: Array | None = None,
    ) -> PointLinearisation:
        """The problem at `estimate`; `leg_offset` e (n, 6) [m or rad] added to the
        actuator readings (the terms')."""
        warm = self.poses
        if isinstance(previous, PointLinearisation):
            warm = (previous.positions, previous.rotations)
        m = self.measurements
        if leg_offset is not None:
            m = dataclasses.replace(m, encoders=m.encoders + leg_offset)
        return chain_point_linearise(
            estimate.chains, estimate.targets, estimate.base_in_tracker, m, self.noise, warm
        )

    def update(self, estimate: ChainPointEstimate, step: Array) -> ChainPointEstimate:
        model = self.model
        chains = estimate.chains.with_theta(estimate.chains.to_theta() + step[:model])
        tb, targets = stepped_instrument(estimate.base_in_tracker, estimate.targets, step[model:])
        return ChainPointEstimate(chains, tb, targets)

    @cached_property
    def _basis(self) -> Array:
        return chain_gauge_basis(self.reference, self.instrument_unknowns, base=self.tracker)

    def gauge_basis(self) -> Array:
        return self._basis

    def regauge(
        self, estimate: ChainPointEstimate, previous: Linearised | None = None
    ) -> tuple[ChainPointEstimate, PointLinearisation]:
        G, H = chain_gauge_transforms(estimate.chains, self.reference)
        tb = estimate.base_in_tracker
        if tb is None:
            G = Transform.identity()  # the points fix the base frame
        moved = ChainPointEstimate(
            chains_in_gauge(estimate.chains, G, H),
            None if tb is None else tb.compose(G.inverse()),
            H.apply(estimate.targets),
        )
        if not isinstance(previous, PointLinearisation):
            return moved, self.linearise(moved)
        # The gauge change moves every pose by (G, H): a warm start for the forward kinematics.
        warm = poses_in_gauge(previous.positions, previous.rotations, G, H)
        return moved, dataclasses.replace(self, poses=warm).linearise(moved)

    def _poses(self) -> tuple[Array, Array]:
        """(n, 3), (n, 3, 3): the reference chains' forward kinematics of the actuator
        readings (IdentifiabilityError naming the first line where it fails)."""
        fk = forward_kinematics(self.reference, self.measurements.encoders)
        if not np.all(fk.ok):
            row = int(np.flatnonzero(~fk.ok)[0])
            raise IdentifiabilityError(
                f"{self.source}: line {csv_line(row)}: forward kinematics of the geometry "
                "fails (wrong actuator units or columns? m for PUS carriages, rad for RSS "
                "motors)"
            )
        return fk.positions, fk.rotations

    def _frame(self) -> str:
        return "tracker" if self.tracker else "base"

    def start(self) -> ChainPointEstimate:
        """Nominal chains, and the frame and targets by alternating Kabsch and least
        squares; InputError when it does not come near the measured points."""
        nominal = self.reference
        start = ChainPointEstimate(nominal, None, self.targets.copy())
        if self.tracker:
            p, R = self._poses()
            scale = float(np.max(np.abs(nominal.platform_joints)))
            tb, c = start_frame_and_targets(p, R, self.targets, self.measurements.points, scale)
            start = ChainPointEstimate(nominal, tb, c)
        lin = self.linearise(start)
        check_point_misfit(
            nominal.design, lin.residuals, self._frame(), self.source, "the nominal design",
            " at the start",
        )  # fmt: skip
        return start

    def held_out_start(self) -> ChainPointEstimate:
        """The reference and the targets and, in the tracker frame, base_in_tracker by a
        Kabsch fit of the predicted points to the measured ones (InputError when they miss
        them: another unit or frame)."""
        chains, targets = self.reference, self.targets
        if not self.tracker:
            return ChainPointEstimate(chains, None, targets)
        p, R = self._poses()
        start = ChainPointEstimate(
            chains, frame_of_points(p, R, targets, self.measurements.points), targets
        )
        at_start = self.linearise(start).residuals
        check_point_misfit(
            chains.design, at_start, "tracker", self.source, "the geometry", " at the start"
        )
        return start

    def subset(self, rows: NDArray[np.intp]) -> Self:
        return dataclasses.replace(self, measurements=self.measurements.subset(rows), poses=None)

    def covariate_poses(
        self, estimate: ChainPointEstimate, lin: Linearised | None
    ) -> tuple[Array, Array]:
        """The platform poses (n, 3), (n, 3, 3) in the base frame at `estimate`."""
        if not isinstance(lin, PointLinearisation):
            lin = self.linearise(estimate)
        return lin.positions, lin.rotations

    def weighting_note(self) -> str:
        unit = reported_actuator_unit(self.reference.architecture)
        k = self.measurements.n_targets
        return f"point measurements: {k} target(s), weighted by {self.noise.describe(unit)}"

    def load_forces(
        self, estimate: ChainPointEstimate, lin: Linearised | None, mass: Array, load: Load
    ) -> Array | None:
        """None: the chain interface gives no statics (no compliance candidate)."""
        return None

    def leg_jacobian(self, estimate: ChainPointEstimate, lin: Linearised) -> Array:
        """d(point residuals)/d(additive actuator offset) (n, 3m, 6): minus the actuator
        lever dy/dq (module docstring)."""
        if not isinstance(lin, PointLinearisation):
            raise CalibError("chain point leg Jacobian: not a point linearisation")
        out: Array = -lin.encoder_lever
        return out

    def trends(
        self, estimate: ChainPointEstimate, alpha: float, leg_offset: Array | None = None
    ) -> tuple[str, ...]:
        """The per-chain drive-scale test on the point residuals: each chain's column
        `dy/dq_i q_i` after the model's own columns are projected out
        (calib.statistics.actuator_trends), as pose data's chains are tested."""
        if not self.trend_test():
            return ()
        lin = self.linearise(estimate, None, leg_offset)
        scale = lin.encoder_lever * self.measurements.encoders[:, None, :]
        tests = drive_scale_tests(lin, self.gauge_basis(), scale)
        return actuator_trend_messages(tests, self.model, alpha)
