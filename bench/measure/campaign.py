"""A measuring campaign on a PUS or RSS machine: poses, settling, sensors, files.

Poses are drawn uniformly in a box around the nominal home (+-`reach` of the platform
radius, +-`turn` rad about each base axis) and kept when the nominal chains reach them
inside the stroke; the commands are their nominal IK, the machine settles noise-free
(bench.sim.chain_session) and the sensors add their noise (seeded: tracker then
encoders). Files (each atomically): the measurement CSV and its sidecar (DESIGN.md's
format, q in m for PUS and rad for RSS), the nominal geometry JSON and, since this is
the bench, the hidden truth's geometry JSON (for checking an identification).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from bench.sim.chain_real import ChainPlatform
from bench.sim.chain_session import ChainSession
from bench.sim.sensors import EncoderModel, TrackerModel
from calib.errors import WorkspaceError
from calib.files.chain_json import write_chain_design
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.sampling import reachable_poses
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.poses import Measurements, write_csv

Array = NDArray[np.float64]
# Candidates drawn per pose wanted, per round (most land inside a machine's stroke).
_OVERSAMPLE = 4
_ROUNDS = 10


def sample_poses(
    chains: ChainSet, n: int, rng: np.random.Generator, reach: float = 0.1, turn: float = 0.1
) -> tuple[Array, Array]:
    """n poses p (n, 3) [m], R (n, 3, 3) the chains reach inside their stroke.

    WorkspaceError when too few of the candidates are reachable (a box too large for it).
    """
    radius = float(np.max(np.linalg.norm(chains.platform_joints, axis=1)))
    box = (reach, radius, turn)
    p, R, drawn = reachable_poses(chains, n, rng, box, _OVERSAMPLE * n, _ROUNDS)
    if len(p) == n:
        return p, R
    count = len(p)
    raise WorkspaceError(
        f"only {count} of {drawn} poses in the box (+-{reach:g} of the "
        f"platform radius, +-{turn:g} rad) are reachable inside the stroke; make it smaller"
    )


@dataclass(frozen=True)
class MeasurePaths:
    """The files of one campaign, named from the CSV: NAME.csv (+ NAME.meta.json),
    NAME.nominal.json, NAME.truth.json."""

    measurements: Path
    nominal: Path
    truth: Path

    @classmethod
    def beside(cls, csv: Path) -> MeasurePaths:
        stem = csv.with_suffix("")
        return cls(
            csv,
            stem.with_name(stem.name + ".nominal.json"),
            stem.with_name(stem.name + ".truth.json"),
        )


def measure(
    platform: ChainPlatform,
    n: int,
    seed: int,
    tracker: TrackerModel,
    encoder: EncoderModel,
    poses: tuple[Array, Array] | None = None,
) -> Measurements:
    """n poses measured on `platform` (poses from `seed`, sensor noise from seed + 1);
    `poses` (n, 3) [m], (n, 3, 3) in the base frame (a plan's) instead of drawn ones."""
    session = ChainSession(platform)
    if poses is None:
        p, R = sample_poses(platform.nominal, n, np.random.default_rng(seed))
    else:
        p, R = poses
    settled = session.settle(session.nominal_commands(p, matrix_to_quat(R)), keep_states=False)
    m = session.measure_settled(settled, tracker, encoder, seed + 1)
    meta = {**m.metadata, "architecture": platform.nominal.architecture, "seed": seed}
    return Measurements(m.positions, m.quaternions, m.encoders, meta)


def write_campaign_files(paths: MeasurePaths, m: Measurements, platform: ChainPlatform) -> None:
    """The CSV (+ sidecar), the nominal and the truth geometry JSON, each atomically."""
    write_csv(m, paths.measurements)
    write_chain_design(platform.nominal.design, paths.nominal)
    write_chain_design(platform.true.design, paths.truth)
