"""Reflector campaigns of PUS and RSS machines for the chain point tests (fixed seeds): the
actuators by the true chains' inverse kinematics and reflectors placed here, not by the
code under test's forward kinematics; the files a real campaign would have."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calib.cli.main import main as calib_main
from calib.estimation.chain_gauge import chain_gauge_transforms, chains_in_gauge
from calib.files.chain_json import chain_design_to_dict
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.frames import Transform
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.points import PointMeasurements, PointNoise, write_point_csv
from tests.chain_campaigns import run_main
from tests.chain_sets import chain_poses, size

Array = NDArray[np.float64]
NOISE = PointNoise(10e-6, 0.0, 1e-6)
NOMINALS: dict[tuple[str, int], PusChains | RssChains] = {
    ("pus", 54): PusChains(default_pus_design(), 54),
    ("pus", 60): PusChains(default_pus_design(), 60),
    ("rss", 66): RssChains(rss_design()),
}


def reflectors(chains: ChainSet, k: int, rng: np.random.Generator) -> Array:
    """k reflectors (k, 3) [m] within the platform's size, up to half of it above."""
    c = rng.uniform(-0.8, 0.8, (k, 3)) * size(chains)
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    return c


def tracker_at(tracker: bool) -> Transform:
    """A tracker standing in the room (turned by about 2 rad), or the base frame itself."""
    if not tracker:
        return Transform.identity()
    return Transform(np.array([1.5, -0.4, 0.3]), rotvec_to_matrix(np.array([0.1, -0.2, 2.0])))


def measure(
    truth: ChainSet,
    c: Array,
    tb: Transform,
    n: int,
    rng: np.random.Generator,
    noise: PointNoise | None = None,
) -> PointMeasurements:
    """n poses in the stroke, their actuators by the true chains' IK, the reflectors c
    (k, 3) seen from tb; with `noise`, Gaussian point and actuator noise."""
    p, R = chain_poses(truth, n, rng)
    q = truth.inverse_kinematics(p, R)
    y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
    if noise is not None:
        y = y + rng.normal(0.0, noise.sigma_point, y.shape)
        q = q + rng.normal(0.0, noise.sigma_encoder, q.shape)
    return PointMeasurements(y, q)


def truth_in_gauge(truth: ChainSet, nominal: ChainSet, tracker: bool) -> tuple[ChainSet, Transform]:
    """The truth in the nominal's gauge, and its platform-frame change H (the targets')."""
    G, H = chain_gauge_transforms(truth, nominal)
    if not tracker:
        G = Transform.identity()
    return chains_in_gauge(truth, G, H), H


def write_campaign(tmp_path: Path, nominal: ChainSet, c0: Array, m: PointMeasurements) -> None:
    nom = chain_design_to_dict(nominal.design, scales=nominal.model == 60)
    nom["targets"] = c0.tolist()
    (tmp_path / "nominal.json").write_text(json.dumps(nom))
    write_point_csv(m, tmp_path / "cal.csv")


def identify_files(tmp_path: Path, model: int, frame: str, *extra: str) -> tuple[int, str, str]:
    return run_main(
        calib_main, "identify", "--nominal", str(tmp_path / "nominal.json"),
        "--measurements", str(tmp_path / "cal.csv"), "--out", str(tmp_path / "result.json"),
        "--model", str(model), "--frame", frame, "--noise-pos", "1e-6", "--noise-enc", "0",
        *extra,
    )  # fmt: skip
