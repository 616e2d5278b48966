"""`--noise estimate` with the non-geometric terms: the REML variance components of the
extended model (calib.statistics.noise_estimate, with the terms' Jacobian columns)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError
from calib.estimation.gauge import allowed_directions
from calib.estimation.paper import SolverOptions
from calib.estimation.problem import N_FRAME, linearise
from calib.estimation.terms_gls import (
    TermModel,
    covariates_at,
    solve_terms,
    term_jacobian,
    term_lengths,
)
from calib.mechanism.design import Design, Model
from calib.mechanism.frames import Frames
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements
from calib.statistics.noise_estimate import START, NoiseEstimate, alternate

Array = NDArray[np.float64]


def estimate_noise_terms(
    nominal: Design,
    m: Measurements,
    model: Model,
    frames: Frames | None,
    tm: TermModel,
    options: SolverOptions | None = None,
) -> NoiseEstimate:
    """GLS of the extended model and REML in turn until the sigmas settle; `frames` the
    closed-form start in the tracker frame (None in the base frame)."""
    opts = options or SolverOptions()
    k = tm.size
    U = None if frames is None else allowed_directions(nominal, model, k + N_FRAME)

    def fitted(noise: PoseNoise) -> tuple[Array, Array, Array]:
        design, coeffs, found, _, _ = solve_terms(nominal, frames, m, model, noise, tm, opts)
        Z = covariates_at(design, m, found, tm)
        lin = linearise(design, m, model, noise, found, term_lengths(Z, coeffs))
        J = np.concatenate(
            [lin.jacobian[..., :model], term_jacobian(Z), lin.jacobian[..., model:]], axis=-1
        )
        if U is not None:
            J = J @ U
        return lin.residuals, J, lin.cofactors()

    def weighting(sigma: Array) -> PoseNoise:
        noise = PoseNoise(float(sigma[0]), float(sigma[1]), float(sigma[2]))
        if not noise.can_weight:
            raise CalibError(
                f"--noise estimate: the residuals leave {noise.describe()}, which cannot "
                "weight them (noise-free data? then any weighting solves them exactly)"
            )
        return noise

    sigma = np.array([START.sigma_position, START.sigma_rotation, START.sigma_encoder])
    noise, components, rounds = alternate(fitted, weighting, START, sigma)
    return NoiseEstimate(noise, components, rounds)
