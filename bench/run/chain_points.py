"""`bench run --architecture pus|rss --tracker points`: a laser tracker following reflectors
on a PUS or RSS machine's platform.

The reflectors are drawn as for UPS (bench.sim.real.HiddenTargets: within the platform's
radius, up to half of it above, nominal positions off by `--target-error`; seed key
TARGETS_KEY of the run's seed), built into the chain model as sites whose positions
MuJoCo's sensors read (in the tracker's frame with `--frame tracker`, else the base
frame), with the point tracker's noise (bench.sim.points) on top. The campaign's files:
the point CSV (`x1,y1,z1,...,q1..q6`) and its sidecar with `point_noise`, the nominal
geometry JSON with the nominal `targets`, the truth with the true ones.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.measure.campaign import MeasurePaths, sample_poses
from bench.recording.chain_scene import ChainRecorder
from bench.sim.chain_real import ChainPlatform
from bench.sim.chain_session import ChainSession
from bench.sim.gauge_truth import TargetErrors
from bench.sim.points import PointTrackerModel, measure_points
from bench.sim.real import HiddenTargets, PointTargets
from bench.sim.sensors import EncoderModel
from calib.estimation.result import IdentificationResult
from calib.files.atomic import atomic_write_text
from calib.files.chain_json import chain_design_to_dict
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.points import PointMeasurements, write_point_csv

Array = NDArray[np.float64]
# The reflectors' seed key beside chain_run's (_VALIDATION_KEY 2, _FRAMES_KEY 3).
TARGETS_KEY = 4


def hidden_chain_targets(
    nominal: ChainSet, count: int, nominal_sigma: float, seed: int
) -> PointTargets:
    """`count` reflectors on the platform, true and nominal (module docstring)."""
    rng = np.random.default_rng([seed, TARGETS_KEY])
    return HiddenTargets(count, nominal_sigma=nominal_sigma).draw(nominal.design, rng)


def measure_chain_points(
    platform: ChainPlatform,
    n: int,
    seed: int,
    tracker: PointTrackerModel,
    encoder: EncoderModel,
    poses: tuple[Array, Array] | None = None,
) -> PointMeasurements:
    """n poses of `platform` (which carries the reflectors) read by the point tracker and
    the encoders (poses from `seed`, sensor noise from seed + 1: the pose tracker's
    streams of bench.measure.campaign.measure); `poses` (n, 3) [m], (n, 3, 3) commanded
    instead of drawn ones."""
    session = ChainSession(platform)
    if poses is None:
        p, R = sample_poses(platform.nominal, n, np.random.default_rng(seed))
    else:
        p, R = poses
    settled = session.settle(session.nominal_commands(p, matrix_to_quat(R)), keep_states=False)
    m = measure_points(settled, tracker, encoder, seed + 1, session.metadata())
    meta = {**m.metadata, "architecture": platform.nominal.architecture, "seed": seed}
    return PointMeasurements(m.points, m.encoders, meta)


def _geometry_text(chains: ChainSet, targets: Array) -> str:
    doc: dict[str, Any] = chain_design_to_dict(chains.design)
    doc["targets"] = np.asarray(targets, dtype=float).tolist()
    return json.dumps(doc, indent=2) + "\n"


def write_point_campaign(
    paths: MeasurePaths, m: PointMeasurements, platform: ChainPlatform
) -> None:
    """The point CSV (+ sidecar), the nominal geometry with the nominal targets and the
    truth with the true ones, each atomically."""
    targets = platform.targets
    if targets is None:
        raise ValueError("write_point_campaign: the platform carries no reflectors")
    write_point_csv(m, paths.measurements)
    atomic_write_text(paths.nominal, _geometry_text(platform.nominal, targets.nominal))
    atomic_write_text(paths.truth, _geometry_text(platform.true, targets.true))


def points_in_base(points: Array, base_in_tracker: Transform | None) -> Array:
    """Measured points (n, m, 3) [m] in the base frame: taken back through the identified
    base_in_tracker when they are in the tracker's frame (None: as they are)."""
    if base_in_tracker is None:
        return points
    out: Array = (points - base_in_tracker.position) @ base_in_tracker.rotation
    return out


def log_chain_targets(
    rec: ChainRecorder,
    targets: PointTargets,
    identification: IdentificationResult | None,
    errors: TargetErrors | None,
    H: Transform,
    points: Array,
) -> None:
    """A point tracker in the chain run's recording (its scene in the gauge frames): the
    measured points (n, m, 3) [m] per pose and as a cloud in the base frame (through the
    identified base_in_tracker), the reflectors nominal, true (moved by the platform's
    gauge change H) and identified, their errors against the truth and their table."""
    frames = None if identification is None else identification.frames
    tb = None if frames is None else frames.base_in_tracker
    rec.log_point_readings(0, points_in_base(points, tb), None, "world/points")
    shown = {"nominal": targets.nominal, "true": H.apply(targets.true)}
    if identification is not None and identification.targets is not None:
        shown["identified"] = identification.targets
    rec.log_targets(shown)
    if errors is not None and identification is not None:
        rec.log_target_errors(errors.rows(), identification.iterations)
        rec.log_text("targets", errors.table())
