"""Fidelity of the bench: how well settled poses satisfy the hidden geometry.

Gravity off, the loops carry no load and the gap closes to round-off. Gravity on, each
soft connect holds its load with a gap set by its compliance: at rest (J a = 0) MuJoCo's
constraint force is f = -(J a - a_ref) / R with a_ref = -K I r, so r = -f R / (K I) per
constraint row (R regulariser, K stiffness, I impedance from mjData.efc_R, efc_KBIP).
The IK residual of a leg is bounded by its gap: |IK_true(pose) - q_i| <= |r_i| / s_i.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from bench.sim.real import RealPlatform
from bench.sim.session import Session, Settled
from bench.sim.workspace import Workspace
from calib.errors import InputError
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.rotations import quat_to_matrix
from mjcf.options import ModelOptions
from mjcf.physical import true_displacements

Array = NDArray[np.float64]


def ik_residuals(true: Design, settled: Settled) -> Array:
    """IK_true(true pose) - encoder (n, 6) [m] of noise-free settled poses (q = (L - L0) / s)."""
    R = quat_to_matrix(settled.quaternions)
    out: Array = true_displacements(true, settled.positions, R) - settled.encoders
    return out


def predicted_gaps(session: Session, settled: Settled) -> Array:
    """Loop gaps (n, 6) [m] that the constraint compliance predicts under the settled load."""
    if settled.states.shape[1] == 0:
        raise InputError("predicted_gaps: needs the settled states (settle with keep_states)")
    model, data = session.model, session.datas[0]
    out = np.empty((settled.states.shape[0], N_LEGS))
    for j, state in enumerate(settled.states):
        mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        data.ctrl[:] = settled.commands[j]
        mujoco.mj_forward(model, data)
        rows = np.flatnonzero(data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        K, imp = data.efc_KBIP[rows, 0], data.efc_KBIP[rows, 2]
        r = -data.efc_force[rows] * data.efc_R[rows] / (K * imp)
        out[j] = np.linalg.norm(r.reshape(N_LEGS, 3), axis=1)
    return out


@dataclass(frozen=True)
class FloorReport:
    """Gravity-on fidelity floor.

    Attributes:
        measured: max |IK_true(pose) - encoder| over legs and poses [m].
        predicted: max compliance-predicted loop gap over legs and poses [m] (a bound).
        steps_mean: mean settle steps.
    """

    measured: float
    predicted: float
    steps_mean: float


def gravity_floor(
    platform: RealPlatform,
    n: int = 50,
    seed: int = 0,
    options: ModelOptions | None = None,
    workspace: Workspace | None = None,
) -> FloorReport:
    """Settle n workspace poses with gravity on, noise-free; measured and predicted floor."""
    base = ModelOptions(gravity=True) if options is None else options
    opts = ModelOptions(**{**base.__dict__, "gravity": True})
    session = Session(platform, opts)
    ws = Workspace() if workspace is None else workspace
    p, q = ws.sample(platform.nominal, n, np.random.default_rng(seed))
    settled = session.settle_poses(p, q)
    measured = float(np.max(np.abs(ik_residuals(platform.true, settled))))
    predicted = float(np.max(predicted_gaps(session, settled)))
    return FloorReport(measured, predicted, float(np.mean(settled.steps)))
