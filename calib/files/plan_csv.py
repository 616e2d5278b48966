"""The pose plan CSV (DESIGN.md "Pose plan CSV") and reading pose sets to evaluate.

    x,y,z,qw,qx,qy,qz,q1,...,q6

the platform pose in the base frame (m, unit wxyz quaternion) and the nominal design's
leg commands that reach it (m); a plan for backlash adds each row's planned approach
directions dir1..dir6, one for payload levels the row's mass [kg]. The header is the
measurement CSV's, so a plan is read back by `calib.observations.poses.read_csv`. An
optional sidecar `<name>.meta.json` holds the planning settings and seed under the key
"plan" (no "noise" key: a plan is not data).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from calib.errors import ConvergenceError, InputError, WorkspaceError
from calib.estimation.chain_model import ChainObservations, register_chain_frames
from calib.estimation.chain_procedure import check_chains_consistent
from calib.estimation.pose_model import register_frames
from calib.estimation.result import Status
from calib.files.atomic import atomic_write_text
from calib.files.chain_json import AnyDesign, chain_design_to_dict
from calib.files.textfile import csv_line
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.design import Design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, platform_in_base
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import matrix_to_quat
from calib.mechanism.terms import Covariates
from calib.observations.noise import PoseNoise
from calib.observations.plausibility import check_consistent, check_quaternion_order
from calib.observations.points import is_point_file, read_point_csv
from calib.observations.poses import Measurements, metadata_path, read_csv, to_csv_text
from calib.planning.candidates import PoseSet

METADATA_KEY = "plan"


def plan_fingerprint(design: AnyDesign) -> str:
    """SHA-256 of the design's canonical JSON (any architecture, leg or drive scales
    written): names the geometry a plan was made for."""
    import hashlib

    text = json.dumps(chain_design_to_dict(design, scales=True), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def plan_measurements(
    design: AnyDesign, poses: PoseSet, covariates: Covariates | None = None
) -> Measurements:
    """The plan as a Measurements table: poses and the nominal actuator commands q (n, 6)
    [m; rad for RSS motors], with the planned term columns (dir1..dir6, mass) when given."""
    p, R = poses.positions, poses.rotations
    if isinstance(design, Design):
        q = inverse_kinematics(design, p, R)
    else:
        q = chains_of(design).inverse_kinematics(p, R)
    return Measurements(poses.positions, matrix_to_quat(poses.rotations), q, {}, covariates)


def plan_csv_text(design: AnyDesign, poses: PoseSet, covariates: Covariates | None = None) -> str:
    """The plan CSV text (repr precision: reading it back gives the same numbers)."""
    return to_csv_text(plan_measurements(design, poses, covariates))


def write_plan(
    path: str | Path,
    design: AnyDesign,
    poses: PoseSet,
    metadata: Mapping[str, Any] | None = None,
    covariates: Covariates | None = None,
) -> list[Path]:
    """Write the plan CSV (with the planned term columns), then (with `metadata`) its
    sidecar, each atomically; the paths."""
    atomic_write_text(path, plan_csv_text(design, poses, covariates))
    written = [Path(path)]
    if metadata is not None:
        side = metadata_path(path)
        meta = {**dict(metadata), "nominal_sha256": plan_fingerprint(design)}
        text = json.dumps({METADATA_KEY: meta}, indent=2, allow_nan=False) + "\n"
        atomic_write_text(side, text)
        written.append(side)
    return written


def check_plan_design(path: str | Path, metadata: Mapping[str, Any], design: AnyDesign) -> None:
    """InputError when a plan's sidecar names another nominal design than `design`."""
    plan = metadata.get(METADATA_KEY)
    if not isinstance(plan, Mapping) or "nominal_sha256" not in plan:
        return
    if plan["nominal_sha256"] != plan_fingerprint(design):
        raise InputError(
            f"{path}: the plan was made for another nominal design (its sidecar's "
            "nominal_sha256 differs from this one's); plan again for this design"
        )


@dataclass(frozen=True, eq=False)
class PoseFile:
    """The pose set of a file to evaluate.

    Attributes:
        poses: platform poses in the base frame.
        frames: the frames registered from it (tracker-frame pose files), else None.
        origin: how the poses were obtained, for the report.
        encoders: (n, 6) the file's encoder readings [m] (the nominal legs of a plan).
        covariates: its term columns (dir1..dir6, mass, temp), or None.
    """

    poses: PoseSet
    frames: Frames | None
    origin: str
    encoders: NDArray[np.float64]
    covariates: Covariates | None = None


def read_pose_set(
    path: str | Path,
    design: Design | ChainSet,
    frame: str = "base",
    noise: PoseNoise | None = None,
) -> PoseFile:
    """The platform poses (base frame) of a plan, pose measurement or point measurement CSV.

    A pose file with frame "base": its poses are platform poses in the base frame (a
    plan, or base-frame measurements); its encoder columns are ignored. With frame
    "tracker" it holds tracker-frame measurements: the frames are registered from its
    encoders with `design` fixed (calib.estimation.registration, weighted by `noise`) and the
    platform poses derived from them. A point file (header x1, ...) has no poses: they
    are the forward kinematics of its encoders by `design`. A chain set (PUS, RSS) reads
    pose files only (calib.estimation.chain_model registers its tracker frames).
    """
    if not isinstance(design, Design):
        return _chain_pose_set(path, design, frame, noise)
    if is_point_file(path):
        points = read_point_csv(path)
        fk = forward_kinematics(design, points.encoders)
        bad = np.flatnonzero(~fk.ok)
        if bad.size:
            raise WorkspaceError(
                f"{path}: line {csv_line(int(bad[0]))}: forward kinematics of the encoders by "
                f"the nominal design fails ({bad.size} of {len(points)} rows)"
            )
        poses = PoseSet(fk.positions, fk.rotations)
        origin = "poses from the nominal forward kinematics of its encoders"
        return PoseFile(poses, None, origin, points.encoders)
    m = read_csv(path)
    check_plan_design(path, m.metadata, design)
    if METADATA_KEY not in m.metadata:  # measured poses: their encoders tell the quaternion order
        check_quaternion_order(design, m.evenly_spaced(2000), str(path))
    if frame != "tracker":
        # Ignored for the score, the encoders still tell poses in the wrong unit or frame
        # (identify's check): scoring such poses would rate a box the plan never sees.
        check_consistent(design, m, str(path), None, "--frame tracker --poses-frame tracker")
        poses = PoseSet(m.positions, m.rotations)
        return PoseFile(poses, None, "encoders ignored", m.encoders, m.covariates)
    if noise is None:
        raise InputError(f"{path}: registering tracker-frame poses needs a pose-tracker noise")
    reg = register_frames(design, m, noise, source=str(path))
    if reg.status != Status.CONVERGED:
        raise ConvergenceError(
            f"{path}: registration of the tracker frames did not converge in {reg.iterations} steps"
        )
    check_consistent(design, m, str(path), reg.frames)
    p, R = platform_in_base(reg.frames, m.positions, m.rotations)
    origin = "encoders ignored, frames registered from its encoders"
    return PoseFile(PoseSet(p, R), reg.frames, origin, m.encoders, m.covariates)


def _chain_pose_set(
    path: str | Path, chains: ChainSet, frame: str, noise: PoseNoise | None
) -> PoseFile:
    """read_pose_set for a chain machine: its encoders checked against its poses
    (calib.estimation.chain_procedure.check_chains_consistent), in the tracker frame
    after registering the frames with the chains fixed."""
    kind = chains.architecture
    if is_point_file(path):
        raise InputError(f"{path}: point data of a {kind} machine: not supported yet")
    m = read_csv(path)
    check_plan_design(path, m.metadata, chains.design)
    if frame != "tracker":
        check_chains_consistent(chains, m, str(path))
        poses = PoseSet(m.positions, m.rotations)
        return PoseFile(poses, None, "encoders ignored", m.encoders, m.covariates)
    if noise is None:
        raise InputError(f"{path}: registering tracker-frame poses needs a pose-tracker noise")
    obs = ChainObservations(chains, m, noise, tracker=True, source=str(path))
    reg = register_chain_frames(obs)
    if reg.status != Status.CONVERGED:
        raise ConvergenceError(
            f"{path}: registration of the tracker frames did not converge in {reg.iterations} steps"
        )
    p, R = platform_in_base(reg.frames, m.positions, m.rotations)
    origin = "encoders ignored, frames registered from its encoders"
    return PoseFile(PoseSet(p, R), reg.frames, origin, m.encoders, m.covariates)
