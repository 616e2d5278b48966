"""Point data with the non-geometric terms: the point observation model
(calib.estimation.point_problem) extended by the terms (calib.estimation.terms_model),
its covariates checked first (each term's column present and varying, else an error
naming the column and what to measure, as for pose data)."""

from __future__ import annotations

import numpy as np

from calib.estimation.point_problem import PointEstimate, PointObservations
from calib.estimation.terms_model import TermModel, TermObservations
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.terms import check_covariates, covariate_matrix
from calib.observations.points import PointNoise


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
    extended = TermObservations(obs, tm)
    extended.check_poses()
    return extended
