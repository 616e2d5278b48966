"""Identified non-geometric terms applied to a later campaign (`calib validate`, `register`).

The terms lengthen the legs by `sum_t c_ti z_tij`; with the encoders read as
`q' = q + (sum_t c_ti z_tij) / s_i` the geometric residual `L0 + s q' - |l|` is the
extended model's, so every held-out figure and registration applies the terms unchanged.
The leg forces are computed at the measured poses in the base frame (in the tracker frame
at the poses the closed-form frames imply: the force's change from a re-registration is
of second order). Point data have no measured pose: the forces are those at the forward
kinematics of the corrected encoders, iterated to their fixed point.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.errors import ConvergenceError
from calib.estimation.problem import base_poses
from calib.estimation.procedure import GUARD_SAMPLE
from calib.estimation.registration import closed_form_frames
from calib.files.textfile import csv_line
from calib.mechanism.design import Design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.terms import (
    TermCoefficients,
    TermSettings,
    check_covariates,
    covariate_matrix,
    term_covariates,
)
from calib.observations.points import PointMeasurements
from calib.observations.poses import Measurements

# Rounds of forward kinematics and leg forces (each shrinks the force's error ~1e5 fold).
_FORCE_ROUNDS = 4


def with_terms_applied(
    design: Design,
    terms: TermCoefficients | None,
    settings: TermSettings,
    m: Measurements,
    frame: str,
    source: str,
) -> Measurements:
    """`m` with the encoders corrected by the identified terms (module docstring); `m`
    itself when there are none. CalibError names a covariate the campaign lacks."""
    if terms is None or not terms.terms:
        return m
    check_covariates(terms.terms, m.covariates, settings, source, varying=False)
    sample = m.evenly_spaced(GUARD_SAMPLE)  # as identify's closed-form start
    frames = None if frame == "base" else closed_form_frames(design, sample, source)
    p, R = base_poses(m, frames)
    Z = covariate_matrix(terms.terms, m.covariates, settings, design, p, R)
    c = terms.vector().reshape(len(terms.terms), -1)
    extra = np.einsum("nit,ti->ni", Z, c)
    q = m.encoders + extra / design.leg_scales
    return Measurements(m.positions, m.quaternions, q, m.metadata, m.covariates)


def with_point_terms_applied(
    design: Design,
    terms: TermCoefficients | None,
    settings: TermSettings,
    m: PointMeasurements,
    source: str,
) -> PointMeasurements:
    """Point data `m` with the encoders corrected by the identified terms (module
    docstring); `m` itself when there are none. CalibError names a missing covariate."""
    if terms is None or not terms.terms:
        return m
    check_covariates(terms.terms, m.covariates, settings, source, varying=False)
    c = terms.vector().reshape(len(terms.terms), -1)
    q = m.encoders
    p0: np.ndarray | None = None
    R0: np.ndarray | None = None
    rounds = _FORCE_ROUNDS if "compliance" in terms.terms else 1
    for _ in range(rounds):
        fk = forward_kinematics(design, q, p0, R0)
        if not np.all(fk.ok):
            row = int(np.flatnonzero(~fk.ok)[0])
            raise ConvergenceError(
                f"{source}: line {csv_line(row)}: forward kinematics of the encoder readings "
                "with the terms fails (legs outside the workspace?)"
            )
        Z = covariate_matrix(
            terms.terms, m.covariates, settings, design, fk.positions, fk.rotations
        )
        q = m.encoders + np.einsum("nit,ti->ni", Z, c) / design.leg_scales
    return PointMeasurements(m.points, q, m.metadata, m.covariates)


def with_chain_terms_applied(
    terms: TermCoefficients | None,
    settings: TermSettings,
    m: Measurements | PointMeasurements,
    source: str,
) -> Measurements | PointMeasurements:
    """A PUS / RSS campaign `m` (poses or points) with the actuator readings corrected by
    the identified terms, `q' = q + sum_t c_ti z_tij` (the chain's terms are additive
    actuator offsets, m or rad, that need no pose); `m` itself when there are none.
    CalibError names a covariate it lacks."""
    if terms is None or not terms.terms:
        return m
    check_covariates(terms.terms, m.covariates, settings, source, varying=False)
    Z = term_covariates(terms.terms, m.covariates, settings, len(m))
    c = terms.vector().reshape(len(terms.terms), -1)
    return dataclasses.replace(m, encoders=m.encoders + np.einsum("nit,ti->ni", Z, c))
