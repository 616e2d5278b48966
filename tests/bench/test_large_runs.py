"""The bench at scale: measurements in bounded batches, poses numbered from the run.

Correctness only, nothing timed: the bench measures the same bits however its poses are
split into batches (and on however many threads), it keeps per pose only what a settle's
outputs need, an error names the pose by the caller's number, and a 20000-pose
`bench run` runs to the end (long runs once failed: 2000 poses for 2 seeds in 3, 5000
poses for all 3).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from bench.common.errors import SimulationError
from bench.run.config import CALIBRATION_WORKSPACE
from bench.sim.fidelity import predicted_gaps
from bench.sim.real import HiddenErrors, RealPlatform
from bench.sim.sensors import EncoderModel, TrackerModel
from bench.sim.session import SETTLED_FIELDS, Session, SettleCriterion
from calib.errors import InputError
from calib.mechanism.design import default_design
from calib.observations.poses import read_csv


@pytest.fixture(scope="module")
def real() -> RealPlatform:
    """The run's machine: its 3 mm joint errors, a 1 % leg-scale error."""
    return RealPlatform.from_seed(default_design(), 11, HiddenErrors(3e-3, scale_sigma=0.01))


@pytest.fixture(scope="module")
def commands(real: RealPlatform) -> np.ndarray:
    """300 commands of the run's calibration workspace (its widest moves)."""
    p, q = CALIBRATION_WORKSPACE.sample(real.nominal, 300, np.random.default_rng(2))
    return Session(real, threads=1).nominal_commands(p, q)


def test_batched_and_unbatched_measurements_are_bit_identical(
    real: RealPlatform, commands: np.ndarray
) -> None:
    whole = Session(real, threads=2, batch=len(commands))
    settled = whole.settle(commands)
    tracker, encoder = TrackerModel(), EncoderModel(resolution=1e-7, noise_sigma=1e-7)
    reference = whole.measure_settled(settled, tracker, encoder, seed=5)
    for threads, batch in ((1, 7), (2, 64), (2, 256)):
        session = Session(real, threads=threads, batch=batch)
        again = session.settle(commands)
        for name in SETTLED_FIELDS:
            assert np.array_equal(getattr(again, name), getattr(settled, name)), (batch, name)
        m = session.measure_settled(again, tracker, encoder, seed=5)
        for name in ("positions", "quaternions", "encoders"):
            assert np.array_equal(getattr(m, name), getattr(reference, name)), (batch, name)
    # A far command that blew up when given as a step settles like the others.
    assert np.max(settled.loop_gap) <= 1e-13


def test_states_are_kept_only_when_asked(real: RealPlatform, commands: np.ndarray) -> None:
    session = Session(real, batch=50)
    kept = session.settle(commands[:120])
    lean = session.settle(commands[:120], keep_states=False)
    assert kept.states.shape == (120, session.home_state.size)
    assert lean.states.shape == (120, 0)
    for name in SETTLED_FIELDS[:-1]:
        assert np.array_equal(getattr(lean, name), getattr(kept, name)), name
    with pytest.raises(InputError, match="needs the settled states"):
        predicted_gaps(session, lean)


def test_an_error_names_the_pose_by_the_callers_number_across_batches() -> None:
    """The failing pose (index 300 of the set, in its third batch of 128) is named as
    pose 1300 when the set starts at pose 1000 of the run."""
    free = RealPlatform.perfect(default_design().with_stroke(None))
    # Given as a step (the bench before commands were ramped), 1e11 m is a bad control.
    session = Session(free, criterion=SettleCriterion(command_step=1e12), batch=128)
    commands = np.full((400, 6), 0.01)
    commands[300, 2] = 1e11
    with pytest.raises(SimulationError, match=r"^pose 1300: MuJoCo warning"):
        session.settle(commands, first=1000)


@pytest.mark.slow
def test_a_20000_pose_bench_run_succeeds(tmp_path: Path) -> None:
    rrd = tmp_path / "big.rrd"
    out, err = io.StringIO(), io.StringIO()
    code = main(["run", "--poses", "20000", "--seed", "1", "--save", str(rrd)], out, err)
    assert code == 0, err.getvalue()
    summary = json.loads((tmp_path / "big.summary.json").read_text())
    assert summary["config"]["poses"] == 20000
    assert summary["identification"]["status"] == "converged"
    assert summary["bench"]["loop_gap_max_m"] <= 1e-13
    assert read_csv(tmp_path / "big.csv").positions.shape == (20000, 3)
