"""Bench-written measurements identify the hidden geometry through `python -m calib identify`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bench.sim.real import RealPlatform
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.session import Session
from bench.sim.workspace import Workspace
from calib.cli.main import main
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.observations.poses import write_csv


def test_noise_free_bench_data_identify_hidden_geometry(tmp_path: Path) -> None:
    real = RealPlatform.from_seed(default_design(), 4)
    p, q = Workspace().sample(real.nominal, 60, np.random.default_rng(8))
    m = Session(real).measure(p, q, TrackerModel.ideal(), EncoderModel(), seed=0)
    write_csv(m, tmp_path / "m.csv")
    write_design(real.nominal, tmp_path / "nominal.json")
    code = main(
        [
            "identify",
            "--nominal",
            str(tmp_path / "nominal.json"),
            "--measurements",
            str(tmp_path / "m.csv"),
            "--out",
            str(tmp_path / "result.json"),
        ]
    )
    assert code == 0
    result = json.loads((tmp_path / "result.json").read_text())
    a = np.array(result["platform_joints"])
    b = np.array(result["base_joints"])
    assert np.max(np.abs(a - real.true.platform_joints)) <= 1e-9
    assert np.max(np.abs(b - real.true.base_joints)) <= 1e-9
