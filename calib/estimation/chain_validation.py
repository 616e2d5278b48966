"""Held-out validation of a PUS or RSS geometry (`calib validate` on such a result).

calib.estimation.validation's figures on the chain observation model: in the tracker
frame the campaign's frames registered to the geometry first (the chain model's start:
FK, closed form, the core's registration); the chain residuals `l - |d|` [m] at the
measured poses; pose errors of the chains' FK of the encoders against the measured
poses; the whitened residuals and the geometry's own share (from the result's std)
for the held-out tests of calib.estimation.validation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import InputError, WorkspaceError
from calib.estimation.chain_model import ChainEstimate, ChainObservations, register_chain_frames
from calib.estimation.geometry_share import EXACT, GeometryShare, geometry_share
from calib.estimation.held_out import Holdout
from calib.estimation.problem import base_poses
from calib.estimation.registration import Registration
from calib.files.textfile import csv_line
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.rotations import pose_error
from calib.observations.noise import PoseNoise
from calib.observations.poses import Measurements

Array = NDArray[np.float64]


def chain_variances(content: dict[str, Any]) -> Array | None:
    """The theta variances (model,) of a result's `parameter_std` (null: 0), None for a
    nominal (no std: exact). The file's fields were checked when it was read."""
    std, model = content.get("parameter_std"), content.get("model")
    if std is None or model is None:
        return None
    out: Array = np.array([0.0 if v is None else v for v in std], dtype=float)[: int(model)] ** 2
    return out


def chain_evaluate(
    chains: ChainSet,
    measurements: Measurements,
    frame: str,
    noise: PoseNoise,
    source: str,
    variances: Array | None = None,
) -> Holdout:
    """Residuals, pose errors, whitened residuals and the geometry's share of `chains` on
    the campaign (module docstring); WorkspaceError naming the first line whose FK fails."""
    obs = ChainObservations(chains, measurements, noise, frame == "tracker", source)
    estimate = obs.start()
    lin = obs.linearise(estimate)
    p, R = base_poses(measurements, estimate.frames)
    fk = forward_kinematics(chains, measurements.encoders, p, R)
    bad = np.flatnonzero(~fk.ok)
    if bad.size:
        raise WorkspaceError(
            f"{source}: forward kinematics fails at line {csv_line(int(bad[0]))} "
            f"({bad.size} of {len(measurements)} poses): actuators outside the workspace?"
        )
    share = EXACT
    if variances is not None:
        W, columns = lin.whitened_jacobian, obs.frame_columns()
        share = geometry_share(
            W[..., : chains.model], variances, None if columns is None else W[..., columns]
        )
    errors = pose_error(fk.positions, fk.rotations, p, R)
    return Holdout(lin.residuals, errors, estimate.frames, lin.whitened, share)


def chain_holdouts(
    identified: PusDesign | RssDesign,
    content: dict[str, Any],
    nominal: Design | PusDesign | RssDesign | None,
    measurements: Measurements,
    frame: str,
    noise: PoseNoise,
    source: str,
) -> tuple[Holdout | None, Holdout]:
    """(before, after): the nominal's Holdout (None without one) and the result's, the
    result's model from its `model` (else the architecture's smallest); InputError when
    the nominal is of another architecture."""
    model = content.get("model")
    chains = chains_of(identified, None if model is None else int(model))
    before = None
    if nominal is not None:
        if isinstance(nominal, Design) or type(nominal) is not type(identified):
            other = "UPS" if isinstance(nominal, Design) else chains_of(nominal).architecture
            raise InputError(
                f"--nominal: its architecture {other} is not the result's {chains.architecture}"
            )
        before = chain_evaluate(
            chains_of(nominal, chains.model), measurements, frame, noise, source
        )
    after = chain_evaluate(chains, measurements, frame, noise, source, chain_variances(content))
    return before, after


def chain_registration(
    identified: PusDesign | RssDesign,
    content: dict[str, Any],
    measurements: Measurements,
    noise: PoseNoise,
    source: str,
) -> tuple[Registration, Array, GeometryShare]:
    """`calib register` on a PUS or RSS result: the campaign's frames with the geometry
    fixed, the chain residuals (n, 6) [m] there and the geometry's share (from the
    result's std) for the held-out tests."""
    model = content.get("model")
    chains = chains_of(identified, None if model is None else int(model))
    obs = ChainObservations(
        chains, measurements, noise, True, source, what=f"{source} (registration)"
    )
    reg = register_chain_frames(obs)
    lin = obs.linearise(ChainEstimate(chains, reg.frames))
    variances = chain_variances(content)
    share = EXACT
    if variances is not None:
        W = lin.whitened_jacobian
        share = geometry_share(W[..., : chains.model], variances, W[..., chains.model :])
    return reg, lin.residuals, share
