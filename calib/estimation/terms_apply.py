"""Identified non-geometric terms applied to a later campaign (`calib validate`, `register`).

The terms lengthen the legs by `sum_t c_ti z_tij`; with the encoders read as
`q' = q + (sum_t c_ti z_tij) / s_i` the geometric residual `L0 + s q' - |l|` is the
extended model's, so every held-out figure and registration applies the terms unchanged.
The leg forces are computed at the measured poses in the base frame (in the tracker frame
at the poses the closed-form frames imply: the force's change from a re-registration is
of second order).
"""

from __future__ import annotations

import numpy as np

from calib.estimation.problem import base_poses
from calib.estimation.procedure import GUARD_SAMPLE
from calib.estimation.registration import closed_form_frames
from calib.mechanism.design import Design
from calib.mechanism.terms import TermCoefficients, TermSettings, check_covariates, covariate_matrix
from calib.observations.poses import Measurements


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
