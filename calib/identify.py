"""The paper's identification: per-chain iterative least squares (Eq. 3-4, Fig. 3).

Each leg's residual depends on its own parameters only, so the problem splits into six
independent problems of 6 parameters (a_i, b_i), or 7 with L0_i for the 42-parameter
model. Each iteration linearises every chain at the current estimate and takes the
least-squares step; it stops when the step is below tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from calib.errors import CalibError, IdentifiabilityError
from calib.geometry import N_LEGS, Design, Model, check_model, parameter_names
from calib.identifiability import check_rank
from calib.kinematics import residual_jacobian_blocks, residuals
from calib.measurements import Measurements
from calib.result import IdentificationResult, IterationRecord

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SolverOptions:
    """Stopping rules of the Gauss-Newton iterations.

    Attributes:
        xtol: stop when the parameter step norm is below this [m]; 1e-13 m is a few
            ulps of metre-scale coordinates, so noise-free data is solved to round-off.
        max_iter: give up (status "max_iterations") after this many steps.
    """

    xtol: float = 1e-13
    max_iter: int = 50

    def __post_init__(self) -> None:
        if not (self.xtol > 0 and np.isfinite(self.xtol)):
            raise CalibError(f"xtol: must be a positive number, got {self.xtol!r}")
        if self.max_iter < 1:
            raise CalibError(f"max_iter: must be >= 1, got {self.max_iter!r}")


def chain_names(leg: int, model: Model) -> tuple[str, ...]:
    """Parameter names of one chain (0-based leg)."""
    names = parameter_names(model)
    idx = list(range(6 * leg, 6 * leg + 6)) + ([36 + leg] if model == 42 else [])
    return tuple(names[k] for k in idx)


def check_distinct_poses(m: Measurements, needed: int) -> None:
    """Raise if fewer than `needed` distinct poses are present (duplicates add nothing)."""
    poses = np.concatenate([m.positions, m.quaternions], axis=1)
    distinct = np.unique(np.round(poses, 12), axis=0).shape[0]
    if distinct < needed:
        raise IdentifiabilityError(
            f"measurements: {distinct} distinct pose(s) ({len(m)} rows) cannot identify "
            f"{needed} parameters per chain; measure at least {needed} distinct poses"
        )


def _chain_theta(design: Design, model: Model) -> Array:
    """(6, 6|7) per-chain parameter rows [a_i, b_i(, L0_i)]."""
    rows = np.concatenate([design.platform_joints, design.base_joints], axis=1)
    if model == 42:
        rows = np.concatenate([rows, design.leg_offsets[:, None]], axis=1)
    return rows


def _design_from_chains(chains: Array, template: Design) -> Design:
    offsets = chains[:, 6] if chains.shape[1] == 7 else template.leg_offsets
    return Design(chains[:, 3:6], chains[:, :3], offsets, template.stroke)


def identify_paper(
    nominal: Design,
    measurements: Measurements,
    model: Model = 36,
    options: SolverOptions | None = None,
) -> IdentificationResult:
    """Identify the geometry from measurements by per-chain iterative least squares.

    Starts from `nominal`; parameter standard deviations are the per-chain residual
    variance times (J_i^T J_i)^-1. Raises IdentifiabilityError when the poses cannot
    determine some parameter direction, naming it.
    """
    check_model(model)
    opts = options or SolverOptions()
    n_chain = 7 if model == 42 else 6
    check_distinct_poses(measurements, n_chain)
    p, R, q = measurements.positions, measurements.rotations, measurements.encoders
    chains = _chain_theta(nominal, model)
    design = nominal
    trace: list[IterationRecord] = []
    status = "max_iterations"
    for it in range(1, opts.max_iter + 1):
        r = residuals(design, p, R, q)
        J = residual_jacobian_blocks(design, p, R, model)
        step = np.empty_like(chains)
        for i in range(N_LEGS):
            if it == 1:
                check_rank(J[:, i, :], chain_names(i, model), f"leg {i + 1}")
            step[i] = np.linalg.lstsq(J[:, i, :], -r[:, i], rcond=None)[0]
        step_norm = float(np.linalg.norm(step))
        trace.append(
            IterationRecord(it, float(np.sqrt(np.mean(r**2))), step_norm, float(np.sum(r**2)))
        )
        chains = chains + step
        design = _design_from_chains(chains, nominal)
        if step_norm <= opts.xtol:
            status = "converged"
            break
    r = residuals(design, p, R, q)
    J = residual_jacobian_blocks(design, p, R, model)
    n = len(measurements)
    cov = np.zeros((model, model))
    singular_values = []
    for i in range(N_LEGS):
        singular_values.append(check_rank(J[:, i, :], chain_names(i, model), f"leg {i + 1}"))
        dof = n - n_chain
        variance = float(r[:, i] @ r[:, i]) / dof if dof > 0 else np.nan
        idx = list(range(6 * i, 6 * i + 6)) + ([36 + i] if model == 42 else [])
        cov[np.ix_(idx, idx)] = variance * np.linalg.inv(J[:, i, :].T @ J[:, i, :])
    s = np.concatenate(singular_values)
    return IdentificationResult(
        design=design,
        model=model,
        method="paper-ils",
        status=status,
        iterations=len(trace),
        residual_rms=float(np.sqrt(np.mean(r**2))),
        parameter_std=np.sqrt(np.diag(cov)),
        covariance=cov,
        condition_number=float(s.max() / s.min()),
        residuals=r,
        trace=tuple(trace),
    )
