"""Held-out validation of a PUS or RSS geometry (`calib validate` on such a result), pose
or point data (point data: chain_point_evaluate on calib.estimation.chain_points).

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
from calib.estimation.chain_points import ChainPointObservations
from calib.estimation.geometry_share import EXACT, GeometryShare, geometry_share
from calib.estimation.held_out import Holdout, PointRegistration
from calib.estimation.problem import base_poses
from calib.estimation.registration import Registration
from calib.estimation.validation import evaluate, target_variances
from calib.files.textfile import csv_line
from calib.mechanism.chains.fk import forward_kinematics
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import Design
from calib.mechanism.rotations import pose_error
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, PointNoise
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
        before = chain_evaluate(
            chains_of(same_architecture(nominal, identified), chains.model), measurements,
            frame, noise, source,
        )  # fmt: skip
    after = chain_evaluate(chains, measurements, frame, noise, source, chain_variances(content))
    return before, after


def same_architecture(
    nominal: Design | PusDesign | RssDesign, identified: PusDesign | RssDesign
) -> PusDesign | RssDesign:
    """The nominal, InputError when its architecture is not the result's."""
    if isinstance(nominal, Design) or type(nominal) is not type(identified):
        other = "UPS" if isinstance(nominal, Design) else chains_of(nominal).architecture
        raise InputError(
            f"--nominal: its architecture {other} is not the result's "
            f"{chains_of(identified).architecture}"
        )
    return nominal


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


def chain_point_variances(content: dict[str, Any]) -> tuple[int, Array, Array | None] | None:
    """(model, theta variances, target variances or None) of a chain result (None for a
    nominal: exact), for calib.estimation.validation.evaluate."""
    var = chain_variances(content)
    if var is None:
        return None
    return var.size, var, target_variances(content)


def chain_point_holdouts(
    identified: PusDesign | RssDesign,
    content: dict[str, Any],
    targets: Array,
    nominal: tuple[Design | PusDesign | RssDesign, Array] | None,
    measurements: PointMeasurements,
    frame: str,
    noise: PointNoise,
    source: str,
) -> tuple[PointRegistration | None, PointRegistration]:
    """(before, after) of point data: the point residuals of the nominal with its targets
    (None without one) and of the result with its targets (m, 3) [m], base_in_tracker
    registered to each in the tracker frame (the one held-out flow,
    calib.estimation.validation.evaluate); the result's model as chain_holdouts'."""
    model = content.get("model")
    chains = chains_of(identified, None if model is None else int(model))
    tracker = frame == "tracker"
    before = None
    if nominal is not None:
        reference = chains_of(same_architecture(nominal[0], identified), chains.model)
        before = evaluate(
            ChainPointObservations(reference, measurements, noise, nominal[1], tracker, source)
        )
    after = evaluate(
        ChainPointObservations(chains, measurements, noise, targets, tracker, source),
        chain_point_variances(content),
    )
    return before, after


def chain_point_registration(
    identified: PusDesign | RssDesign,
    content: dict[str, Any],
    targets: Array,
    measurements: PointMeasurements,
    noise: PointNoise,
    source: str,
) -> PointRegistration:
    """`calib register` of point data on a PUS or RSS result: base_in_tracker with the
    chains and the targets (m, 3) [m] fixed, the geometry's share from the result's std."""
    model = content.get("model")
    chains = chains_of(identified, None if model is None else int(model))
    obs = ChainPointObservations(chains, measurements, noise, targets, True, source)
    return evaluate(obs, chain_point_variances(content))
