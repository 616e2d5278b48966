"""Point data with the non-geometric terms: the point observation model
(calib.estimation.point_problem) extended by the terms (calib.estimation.terms_model),
its covariates checked first (each term's column present and varying, else an error
naming the column and what to measure, as for pose data)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.observation import Linearised
from calib.estimation.point_forward import PointLinearisation
from calib.estimation.point_problem import (
    PointEstimate,
    PointObservations,
)
from calib.estimation.terms_model import TermModel, TermObservations
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.terms import Covariates, Load, check_covariates, covariate_matrix, leg_forces
from calib.observations.points import PointNoise

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PointLegLengths(PointObservations):
    """Point data whose legs take an additive length (calib.estimation.terms_model's base):
    the forward kinematics closes on `L0 + s q + e` (PointObservations.leg_offset)."""

    poses_follow_lengths = True  # the poses are the forward kinematics of the legs

    @property
    def covariates(self) -> Covariates | None:
        return self.measurements.covariates

    def linearise(
        self,
        estimate: PointEstimate,
        previous: Linearised | None = None,
        leg_offset: Array | None = None,
    ) -> PointLinearisation:
        obs = self if leg_offset is None else dataclasses.replace(self, leg_offset=leg_offset)
        return PointObservations.linearise(obs, estimate, previous)

    def covariate_poses(
        self, estimate: PointEstimate, lin: Linearised | None
    ) -> tuple[Array, Array]:
        """The platform poses (n, 3), (n, 3, 3) in the base frame: the forward kinematics
        of `lin` (at `estimate`), else of the encoders alone."""
        if not isinstance(lin, PointLinearisation):
            lin = self.linearise(estimate)
        return lin.positions, lin.rotations

    def load_forces(
        self, estimate: PointEstimate, lin: Linearised | None, mass: Array, load: Load
    ) -> Array:
        """The leg forces (n, 6) [N] of the pose masses (n,) [kg] at the covariate poses."""
        return leg_forces(estimate.design, *self.covariate_poses(estimate, lin), mass, load)

    def leg_jacobian(self, estimate: PointEstimate, lin: Linearised) -> Array:
        """dr/dL (n, 3m, 6): minus the encoder lever G = dy/dq over the leg scales."""
        if not isinstance(lin, PointLinearisation):
            raise CalibError("point leg Jacobian: not a point linearisation")
        out: Array = -lin.encoder_lever / estimate.design.leg_scales[None, None, :]
        return out

    def trends(
        self, estimate: PointEstimate, alpha: float, leg_offset: Array | None = None
    ) -> tuple[str, ...]:
        obs = self if leg_offset is None else dataclasses.replace(self, leg_offset=leg_offset)
        return PointObservations.trends(obs, estimate, alpha)


def point_leg_lengths(obs: PointObservations) -> PointLegLengths:
    """`obs` as a model that takes an additive leg length (the same data and noise)."""
    return PointLegLengths(**{f.name: getattr(obs, f.name) for f in dataclasses.fields(obs)})


def point_terms(
    obs: PointObservations, tm: TermModel
) -> TermObservations[PointEstimate, PointNoise]:
    """`obs` extended by the terms `tm`, once the campaign's covariates can carry them and
    the poses are enough for the extra unknowns (CalibError naming the column)."""
    m, source = obs.measurements, obs.source
    forces = None
    if "compliance" in tm.terms and (m.covariates is not None or tm.settings.load is not None):
        # The legs' forces at the nominal poses of the encoders: whether they vary.
        fk = forward_kinematics(obs.reference, m.encoders)
        if np.all(fk.ok):
            forces = covariate_matrix(
                ("compliance",), m.covariates, tm.settings, obs.reference, fk.positions,
                fk.rotations,
            )[..., 0]  # fmt: skip
    check_covariates(tm.terms, m.covariates, tm.settings, source, forces)
    extended = TermObservations(point_leg_lengths(obs), tm)
    extended.check_poses()
    return extended
