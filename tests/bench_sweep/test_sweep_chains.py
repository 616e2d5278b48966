"""`bench sweep --architecture pus|rss`: chain machines against the hidden truth and the bound.

Noise-free on the MuJoCo chain bench every parameter comes back; with noise, GLS's errors
follow the gauge-fixed Cramer-Rao bound of the chain observation model and its reported
std are honest, the paper's per-chain method follows its least-squares sandwich; the
outputs read back; options of UPS-only features are refused by name.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.cli import main
from bench.recording.readback import layout_problems, read_layout
from bench.sweep.chain_scene import make_chain_scene
from bench.sweep.chain_trials import chain_bounds
from bench.sweep.executors import LocalExecutor
from bench.sweep.experiment import SweepConfig, run_sweep
from bench.sweep.table import parameter_blocks
from calib.estimation.chain_procedure import identify_chain_measurements
from calib.estimation.noise_source import NoiseChoice
from calib.observations.poses import Measurements
from tests.monte_carlo import mean_square_band
from tests.rrd_read import rrd_column

# Noise 1e-15 m (5e-15 rad): its effect on the parameters (the bound, ~100 times the
# noise on these pose sets) is 1e-13, below the MuJoCo bench's floor (settled poses on the
# true chains' kinematics to ~1e-13 m, amplified by the same factor to ~1e-11); measured
# 7e-12 at most over the four cases. The tolerance keeps a decade above that floor.
NOISE_FREE = 1e-15
FLOOR = 1e-10  # [m, rad, -]


@pytest.mark.parametrize(
    ("architecture", "model", "frame", "scale"),
    [("pus", 60, "base", 1e-3), ("pus", 54, "tracker", 0.0), ("rss", 66, "base", 0.0),
     ("rss", 66, "tracker", 0.0)],
)  # fmt: skip
def test_a_noise_free_chain_sweep_recovers_every_parameter(
    tmp_path: Path, architecture: str, model: int, frame: str, scale: float
) -> None:
    config = SweepConfig(
        sigma_positions=(NOISE_FREE,), trials=1, poses=(30,), validation_poses=5,
        architecture=architecture, model=model, frame=frame, scale_sigma=scale,
    )  # fmt: skip
    outcome = run_sweep(config, tmp_path)
    assert outcome.rows is not None
    lines = (tmp_path / "sweep.journal.jsonl").read_text().splitlines()[1:]
    (record,) = (json.loads(line) for line in lines)
    assert set(record) == {"key", *config.estimators}
    for name in config.estimators:
        error = np.array(record[name]["error"])
        assert error.shape == (model,)
        assert np.max(np.abs(error)) < FLOOR, (name, np.max(np.abs(error)))
    for row in outcome.rows:
        assert row.val_position_rms < FLOOR and row.val_rotation_rms < FLOOR, row
        # The nominal is millimetres off: the comparison has something to find.
        assert row.before_position_rms is not None and row.before_position_rms > 1e-4
        assert row.converged_fraction == 1.0


TRIALS = 100  # 4-sd bands: a false alarm about once in 10^4 per check
LEVEL = 1e-6  # first-order regime of these pose sets (at 10 um the weak directions bias)


def _sweep(tmp_path: Path, **machine: Any) -> tuple[SweepConfig, dict[str, Any]]:
    config = SweepConfig(
        sigma_positions=(LEVEL,), trials=TRIALS, poses=(40,), simulator="analytic", **machine
    )
    pool = LocalExecutor(2)
    try:
        outcome = run_sweep(config, tmp_path, pool, chunk=10)
    finally:
        pool.close()
    assert outcome.rows is not None
    return config, {r.estimator: r for r in outcome.rows}


def _correlation(C: Any) -> Any:
    d = 1 / np.sqrt(np.diag(C))
    return C * d[:, None] * d[None, :]


@pytest.mark.slow
@pytest.mark.parametrize(
    "machine",
    [{"architecture": "pus", "model": 60, "scale_sigma": 1e-3},
     {"architecture": "rss", "model": 66, "frame": "tracker"}],
)  # fmt: skip
def test_gls_on_chains_attains_the_bound_and_reports_honest_std(
    tmp_path: Path, machine: dict[str, Any]
) -> None:
    config, rows = _sweep(tmp_path, **machine)
    scene = make_chain_scene(config, 0, 0)  # the scene the sweep simulated
    crb, sandwich = chain_bounds(scene, config.noise(0))
    lengths, angles, scales = parameter_blocks(config)
    gls = rows["gls"]
    assert math.isclose(gls.bound_std, math.sqrt(np.mean(np.diag(crb)[lengths])), rel_tol=1e-9)
    for ratio, block in (
        (gls.ratio, lengths),
        (gls.angle_ratio, angles),
        (gls.scale_ratio, scales),
    ):
        if block.size:
            assert ratio is not None
            assert abs(ratio**2 - 1) < mean_square_band(crb[np.ix_(block, block)], TRIALS), gls
    assert abs(gls.z_rms**2 - 1) < mean_square_band(_correlation(crb), TRIALS), gls
    assert gls.converged_fraction == 1.0
    assert gls.before_position_rms is not None
    if config.frame == "base":
        assert gls.val_position_rms < gls.before_position_rms * 1e-2
        # The paper's method follows its own theory, the sandwich, which GLS beats.
        assert sandwich is not None
        paper = rows["paper"]
        assert paper.predicted_std is not None and paper.rmse_over_predicted is not None
        band = mean_square_band(sandwich[np.ix_(lengths, lengths)], TRIALS)
        assert abs(paper.rmse_over_predicted**2 - 1) < band, paper
        assert paper.predicted_std > gls.bound_std
    else:
        # In the tracker frame the base frame is the gauge of the identified joints, known
        # to their std (~0.1 mm here): validation poses there err by as much.
        assert gls.val_position_rms < gls.before_position_rms
        assert sandwich is None and set(rows) == {"gls"}


@pytest.mark.parametrize(
    ("architecture", "model", "frame"),
    [("pus", 60, "base"), ("pus", 60, "tracker"), ("rss", 66, "base"), ("rss", 66, "tracker")],
)
def test_the_chain_bound_is_the_noise_free_identifications_covariance(
    architecture: str, model: int, frame: str
) -> None:
    # The table's bound (the core's gauge-fixed covariance at the truth in the gauge) and
    # GLS's reported covariance from the bench scene's noise-free data, linearised at its
    # own solution and gauge: one matrix (measured to 5e-11 of the std products).
    config = SweepConfig(
        sigma_positions=(1e-6,), poses=(20,), architecture=architecture, model=model,
        frame=frame, scale_sigma=1e-3 if model == 60 else 0.0,
    )  # fmt: skip
    scene = make_chain_scene(config, 0, 0)
    crb, _ = chain_bounds(scene, config.noise(0))
    m = Measurements(scene.measured_positions, scene.measured_quaternions, scene.encoders)
    found = identify_chain_measurements(
        scene.nominal.design, m, model, "gls", NoiseChoice(config.noise(0), "given"), frame=frame
    )
    std = np.sqrt(np.diag(crb))
    assert np.max(np.abs(found.covariance[:model, :model] - crb) / np.outer(std, std)) < 1e-6


def _cli(
    out: Path, *extra: str, noise: str = "1e-6,1e-5", poses: str = "20"
) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    args = ["sweep", "--out", str(out), "--noise-pos", noise, "--trials", "3", "--poses",
            poses, "--simulator", "analytic", "--executor", "serial", *extra]  # fmt: skip
    code = main(args, stdout, stderr)
    return code, stdout.getvalue(), stderr.getvalue()


def test_a_chain_sweep_writes_and_resumes_its_table_and_recording(tmp_path: Path) -> None:
    code, stdout, stderr = _cli(tmp_path, "--architecture", "rss")
    assert code == 0, stderr
    assert "a RMSE urad" in stdout.splitlines()[0] and "before pos um" in stdout.splitlines()[0]
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["config"]["architecture"] == "RSS" and doc["config"]["model"] == 66
    rows = doc["rows"]
    assert [(r["sigma_position"], r["estimator"]) for r in rows] == [
        (1e-6, "paper"), (1e-6, "gls"), (1e-5, "paper"), (1e-5, "gls")
    ]  # fmt: skip
    assert all(r["scale_rmse"] is None and r["angle_rmse"] > 0 for r in rows)
    csv = (tmp_path / "sweep.csv").read_text().splitlines()
    assert csv[0].endswith(
        "angle_rmse,angle_bound_std,angle_ratio,before_position_rms,before_rotation_rms"
    )
    assert len(csv) == 1 + len(rows)
    rrd = tmp_path / "sweep.rrd"
    logged = [v[0] for v in rrd_column(rrd, "/sweep/n20/angle_rmse/gls", "Scalars:scalars")]
    expected = [math.log10(r["angle_rmse"]) for r in rows if r["estimator"] == "gls"]
    assert np.allclose(logged, expected, rtol=0, atol=1e-12)
    # Its layout: per number of poses the lengths [um] and the angles [urad] charts too.
    assert layout_problems(rrd) == []
    views, _ = read_layout(rrd)
    titles = {v.name for v in views if v.kind == "2D"}
    assert (
        len(titles) == 4
        and {
            "length RMSE and bound [µm] vs noise [µm], log-log, 20 poses",
            "direction and angle RMSE and bound [µrad] vs noise [µm], log-log, 20 poses",
        }
        <= titles
    )
    (labels,) = rrd_column(rrd, "/charts/n20/angle_rmse/text", "Points2D:labels")
    assert "Cramér-Rao bound" in labels and "µrad" in labels
    (text,) = rrd_column(rrd, "/log/sweep_config", "TextLog:text")
    assert '"architecture": "RSS"' in text[0]
    # The same command again resumes every trial from the journal: the same table.
    before = (tmp_path / "sweep.csv").read_text()
    code, stdout, _ = _cli(tmp_path, "--architecture", "rss")
    assert code == 0 and "0 trials run (6 resumed from the journal)" in stdout
    assert (tmp_path / "sweep.csv").read_text() == before


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--architecture", "pus", "--model", "66"],
         "--model: 66 is not a model of PUS chains; --architecture pus takes --model 54 or 60"),
        (["--model", "54"],
         "--model: 54 is a PUS or RSS model; --architecture ups takes 36, 42 or 48"),
        (["--architecture", "rss", "--tracker", "points"],
         "--tracker: not supported with --architecture rss yet"),
        (["--architecture", "pus", "--terms", "thermal"],
         "--terms: not supported with --architecture pus yet"),
        (["--architecture", "pus", "--backlash", "1e-5"],
         "--backlash: not supported with --architecture pus yet"),
        (["--architecture", "rss", "--payload", "10"],
         "--payload: not supported with --architecture rss yet"),
        (["--architecture", "pus", "--offset-error", "1e-3"],
         "--offset-error: not supported with --architecture pus yet"),
        (["--architecture", "pus", "--scale-error", "1e-3"],
         "--scale-error: the 54-parameter PUS model has no drive scales; use --model 60"),
        (["--architecture", "rss", "--noise-enc", "0.5"],
         "--noise-enc (RSS motor angles): 0.5 rad is implausible noise"),
        (["--architecture", "rss", "--poses", "11"],
         "--poses: each count must be >= 12 (one more than the identification needs)"),
    ],
)  # fmt: skip
def test_what_a_chain_sweep_does_not_take_is_one_line_before_any_work(
    tmp_path: Path, extra: list[str], message: str
) -> None:
    out = tmp_path / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    code = main(["sweep", "--out", str(out), "--noise-pos", "1e-6", *extra], stdout, stderr)
    assert code == 2 and stdout.getvalue() == ""
    lines = stderr.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), lines
    assert not out.exists()


def test_a_calibration_worse_than_the_nominal_is_said_loudly(tmp_path: Path) -> None:
    # In the tracker frame the validation is in the gauge frame, known only as well as the
    # joints: at 100 um on 40 poses (a bound of 12 mm) the calibrated model validates worse
    # than the nominal, and the sweep says so; at 1 um it does not.
    code, _, stderr = _cli(
        tmp_path, "--architecture", "rss", "--frame", "tracker", noise="1e-6,1e-4", poses="40"
    )
    assert code == 0, stderr
    warnings = [line for line in stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1, warnings
    assert warnings[0].startswith("warning: 40 poses at --noise-pos 0.0001 m, gls: the validation")
    assert "is not below the nominal's" in warnings[0]


def test_a_chain_sweep_gives_the_same_table_on_any_executor(tmp_path: Path) -> None:
    config = SweepConfig(
        sigma_positions=(1e-6, 1e-5), trials=3, poses=(20,), draws=2, simulator="analytic",
        architecture="pus", model=60, scale_sigma=1e-3,
    )  # fmt: skip
    run_sweep(config, tmp_path / "serial")
    pool = LocalExecutor(2)
    try:
        run_sweep(config, tmp_path / "local", pool, chunk=2)
    finally:
        pool.close()
    serial, local = ((tmp_path / f / "sweep.csv").read_bytes() for f in ("serial", "local"))
    assert serial == local
