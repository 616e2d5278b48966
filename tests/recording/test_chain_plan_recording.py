"""The recording of a PUS or RSS run with planned calibration poses, read back from the
`.rrd`: the plan's tab as a UPS run's (the planned poses over the chains' rails or crank
circles, the random validation targets, the criterion per exchange pass) and a first
screen without an empty view, the residuals named per chain; a run with random poses
has no plan in its recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.recording.readback import layout_problems, read_layout, shown_entities
from bench.run.chain_poses import plan_chain_poses
from bench.run.chain_run import ChainRunConfig, run_chain_experiment
from bench.sim.chain_parameters import nominal_chains
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.noise import PoseNoise
from tests.rrd_read import rrd_column

POSES, VALIDATION, SEED = 16, 5, 1
# Rerun stores float32: 1e-7 relative of a metre-scale scene.
FLOAT32 = 1e-6


@pytest.mark.parametrize(("kind", "model"), [("PUS", 54), ("RSS", 66)])
def test_a_planned_chain_run_records_its_plan(kind: str, model: int, tmp_path: Path) -> None:
    config = ChainRunConfig(
        kind, model, seed=SEED, poses=POSES, validation=VALIDATION,
        recording=tmp_path / "run.rrd",
    )  # fmt: skip
    run_chain_experiment(config)
    rrd = config.recording
    assert layout_problems(rrd) == []
    # The planner is seeded: the same plan again from the run's nominal, noise and frame.
    nominal = nominal_chains(kind, model)
    noise = PoseNoise(config.noise_pos, config.noise_rot, 0.0)
    plan = plan_chain_poses(nominal, POSES, noise, config.frame, SEED)
    (origins,) = rrd_column(rrd, "/world/plan/planned/origins", "Points3D:positions")
    np.testing.assert_allclose(np.asarray(origins), plan.positions, rtol=0, atol=FLOAT32)
    # Each planned pose's platform outline through the nominal platform joints, closed.
    (outlines,) = rrd_column(rrd, "/world/plan/planned/outlines", "LineStrips3D:strips")
    R = quat_to_matrix(plan.quaternions)
    tops = plan.positions[:, None, :] + np.einsum("njk,ik->nij", R, nominal.platform_joints)
    np.testing.assert_allclose(
        np.asarray(outlines, dtype=float), np.concatenate([tops, tops[:, :1]], axis=1),
        rtol=0, atol=FLOAT32,
    )  # fmt: skip
    # The cyan points are the validation poses: where the validation's error arrows start.
    (random,) = rrd_column(rrd, "/world/plan/random_validation", "Points3D:positions")
    (arrows,) = rrd_column(rrd, "/world/validation_fk/before", "Arrows3D:origins")
    assert len(random) == VALIDATION
    np.testing.assert_allclose(np.asarray(random), np.asarray(arrows), rtol=0, atol=FLOAT32)
    # The criterion per exchange pass, one series per start, in um on its own timeline.
    trace = plan.trace
    assert trace is not None and trace.exchanges is not None
    for start in np.unique(trace.restart):
        rows = trace.restart == start
        entity = f"/plan/criterion_um/start_{start}"
        recorded = [v[0] for v in rrd_column(rrd, entity, "Scalars:scalars")]
        assert recorded == pytest.approx(list(trace.criterion[rows] * 1e6), rel=1e-12)
        assert rrd_column(rrd, entity, "exchange") == list(trace.iteration[rows])
        exchanges = rrd_column(rrd, f"/plan/exchanges/start_{start}", "Scalars:scalars")
        assert [v[0] for v in exchanges] == list(trace.exchanges[rows])
    views, _ = read_layout(rrd)
    shown = shown_entities(rrd)
    names = {v.name for v in views}
    tab = f"plan [m]: {POSES} planned poses (magenta), {VALIDATION} random validation (cyan)"
    # The plan drawn over the nominal machine's rails (PUS) or crank circles (RSS).
    for entity in ("/world/plan/planned/origins", "/world/plan/random_validation",
                   "/world/base/paths/nominal", "/world/base/joints/nominal"):  # fmt: skip
        assert entity in shown[tab], entity
    scene = next(name for name in names if name.startswith(f"bench [m]: {kind}"))
    assert not any(e.startswith("/world/plan/") for e in shown[scene])
    assert "planner: D-criterion [µm, log] per pass" in names
    ((text,),) = rrd_column(rrd, "/log/plan", "TextLog:text")
    assert f"plan: {POSES} calibration poses, planned in the run" in text
    assert "exchange trace from the planner in this run" in text
    # The residuals are a chain's: the series, the chart's legend and the hover labels.
    chains = [f"chain {i}" for i in range(1, 7)]
    assert rrd_column(rrd, "/residuals/legs_um", "SeriesLines:names") == [chains]
    (legend,) = rrd_column(rrd, "/charts/leg_residuals/text", "Points2D:labels")
    assert set(chains) <= set(legend)
    (labels,) = rrd_column(rrd, "/world/base/joints/true", "Points3D:labels")
    assert labels == [f"{c} (true)" for c in chains]
    (labels,) = rrd_column(rrd, "/world/base/errors/joints", "Arrows3D:labels")
    assert all(label.endswith(f", {c}") for label, c in zip(labels, chains, strict=True))
    assert not any("leg" in str(t) for t in legend)


def test_a_chain_run_of_random_poses_records_no_plan(tmp_path: Path) -> None:
    config = ChainRunConfig(
        "RSS", 66, seed=SEED, poses=POSES, validation=VALIDATION, pose_choice="random",
        recording=tmp_path / "run.rrd",
    )  # fmt: skip
    run_chain_experiment(config)
    assert layout_problems(config.recording) == []
    views, _ = read_layout(config.recording)
    assert not any(v.name.startswith(("plan", "planner")) for v in views)
    for entity in ("/world/plan/planned/origins", "/plan/criterion_um/start_0", "/log/plan"):
        assert rrd_column(config.recording, entity, "Points3D:positions") == []
        assert rrd_column(config.recording, entity, "Scalars:scalars") == []
        assert rrd_column(config.recording, entity, "TextLog:text") == []
