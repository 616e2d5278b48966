"""A sweep that fails or is interrupted: the message names the trial (and blames the noise
only near its bound), nothing empty is left behind, and a restart keeps the earlier
sweep's outputs until it writes its own (and says so when a restart fails)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import pytest

from bench.cli import main
from bench.sweep.config import SweepConfig
from bench.sweep.executors import SerialExecutor
from bench.sweep.experiment import run_sweep
from bench.sweep.trials import NEAR_BOUND_FRACTION, noise_near_bound
from calib.errors import ConvergenceError
from calib.estimation.methods import METHODS
from calib.estimation.result import IdentificationResult

SMALL = ["--trials", "2", "--poses", "20", "--simulator", "analytic", "--executor", "serial"]
HINT = (
    "likely cause: the noise is too large for the design (the identified model is far off), "
    "or the noise is not given in metres (--noise-pos) and radians"
)


def _sweep(out: Path | str, *args: str) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    code = main(["sweep", "--out", str(out), *args], stdout, stderr)
    return code, stdout.getvalue(), stderr.getvalue()


def _error_line(stderr: str) -> str:
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, stderr
    return errors[0]


def test_a_failed_validation_names_level_trial_estimator_and_stage(tmp_path: Path) -> None:
    out = tmp_path / "f2"
    code, stdout, stderr = _sweep(out, "--noise-pos", "1e-2", *SMALL)
    assert code == 2 and stdout == ""
    assert _error_line(stderr) == (
        "error: sweep trial at --noise-pos 0.01 m (level 1 of 1), 20 poses, draw 1, trial 1 "
        "of 2, estimator paper, validation: forward kinematics of the identified model failed "
        "(near-singular Jacobian) at 11 of 20 validation poses (first: 2, 5, 6, 9, 13, "
        f"counting from 1); {HINT}"
    )
    assert not out.exists()  # failed on its first trial: no journal, no folder


class _FailingGls:
    """GLS that raises from its `fail_at`-th call on (the paper's method runs first)."""

    def __init__(self, fail_at: int) -> None:
        self.calls, self.fail_at = 0, fail_at
        self.real = METHODS["gls"]

    def __call__(self, *args: Any) -> IdentificationResult:
        self.calls += 1
        if self.calls >= self.fail_at:
            raise ConvergenceError("identification did not converge in 50 iterations")
        return self.real(*args)


def test_a_failed_identification_names_its_stage_and_keeps_an_existing_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(METHODS, "gls", _FailingGls(1))
    code, _, stderr = _sweep(tmp_path, "--noise-pos", "1e-5,1e-4", *SMALL)
    assert code == 2
    # 10 um is far below the noise bound (15 mm on this design): no guess at the cause.
    assert _error_line(stderr) == (
        "error: sweep trial at --noise-pos 1e-05 m (level 1 of 2), 20 poses, draw 1, trial 1 "
        "of 2, estimator gls, identification: identification did not converge in 50 "
        "iterations"
    )
    assert list(tmp_path.iterdir()) == []  # the folder was the user's: kept, left empty


def test_a_failure_near_the_noise_bound_names_the_noise_as_likely_cause(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(METHODS, "paper", _FailingGls(1))  # the paper's method runs first
    code, _, stderr = _sweep(tmp_path, "--noise-pos", "4e-3", *SMALL)
    assert code == 2
    assert _error_line(stderr) == (
        "error: sweep trial at --noise-pos 0.004 m (level 1 of 1), 20 poses, draw 1, trial 1 "
        "of 2, estimator paper, identification: identification did not converge in 50 "
        f"iterations; {HINT}"
    )


@pytest.mark.parametrize(
    ("position", "encoder", "rot_per_pos", "near"),
    [
        (1e-5, 0.0, 5.0, False),
        (0.99 * NEAR_BOUND_FRACTION * 0.015, 0.0, 5.0, False),  # bound: 5 % of radius 0.3 m
        (1.01 * NEAR_BOUND_FRACTION * 0.015, 0.0, 5.0, True),
        (1e-5, 4e-3, 5.0, True),  # the encoder noise near its bound
        (1e-3, 0.0, 30.0, True),  # 0.03 rad: the orientation noise near its 0.1 rad bound
    ],
)
def test_the_noise_is_blamed_only_near_its_bound(
    position: float, encoder: float, rot_per_pos: float, near: bool
) -> None:
    config = SweepConfig(
        sigma_positions=(position,), sigma_encoder=encoder, rotation_per_position=rot_per_pos
    )
    assert noise_near_bound(config, 0) is near


def test_a_sweep_that_fails_after_finished_trials_keeps_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(METHODS, "gls", _FailingGls(2))  # after the first trial
    config = SweepConfig(sigma_positions=(1e-5,), trials=2, poses=(20,), simulator="analytic")
    with pytest.raises(ConvergenceError, match=r"trial 2 of 2, estimator gls"):
        run_sweep(config, tmp_path / "out", SerialExecutor(), chunk=1)
    lines = (tmp_path / "out" / "sweep.journal.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[1])["key"] == [0, 0, 0, 0]


class _InterruptAfter:
    """A progress bar that raises KeyboardInterrupt (Ctrl-C) after n trials (0: at start)."""

    def __init__(self, n: int) -> None:
        self.n, self.done = n, 0

    def start(self, label: str, total: int) -> None:
        if self.n == 0:
            raise KeyboardInterrupt

    def advance(self, k: int = 1) -> None:
        self.done += k
        if self.done >= self.n:
            raise KeyboardInterrupt

    def finish(self, note: str = "") -> None:
        pass


def _fake_record(path: Path, config: SweepConfig, rows: list[dict[str, Any]]) -> None:
    path.write_text("a recording\n")


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_an_interrupted_restart_keeps_the_old_outputs_until_it_writes_its_own(
    tmp_path: Path,
) -> None:
    old = SweepConfig(sigma_positions=(1e-6,), trials=5, poses=(20,), simulator="analytic")
    run_sweep(old, tmp_path, SerialExecutor(), record=_fake_record)
    outputs = ["sweep.csv", "sweep.json", "sweep.rrd"]
    before = {name: (tmp_path / name).read_bytes() for name in outputs}
    new = SweepConfig(sigma_positions=(1e-5, 1e-4), trials=4, poses=(30,), simulator="analytic")
    with pytest.raises(KeyboardInterrupt):
        run_sweep(
            new, tmp_path, SerialExecutor(), _InterruptAfter(4), record=_fake_record, restart=True
        )
    # The old journal is gone (the new one took its place); the old outputs are unchanged.
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*outputs, "sweep.journal.jsonl"])
    assert {name: (tmp_path / name).read_bytes() for name in outputs} == before
    header = json.loads((tmp_path / "sweep.journal.jsonl").read_text().splitlines()[0])
    assert header["digest"] == new.digest()
    # Resumed to the end: the new outputs replace the old ones.
    outcome = run_sweep(new, tmp_path, SerialExecutor(), record=_fake_record)
    assert outcome.resumed == 4 and outcome.ran == 4
    assert json.loads((tmp_path / "sweep.json").read_text())["digest"] == new.digest()
    # Interrupted before any trial finished: nothing is kept.
    with pytest.raises(KeyboardInterrupt):
        run_sweep(new, tmp_path / "b", SerialExecutor(), _InterruptAfter(0), record=_fake_record)
    assert not (tmp_path / "b").exists()


def test_a_failed_restart_keeps_the_old_outputs_and_says_so(tmp_path: Path) -> None:
    out = tmp_path / "s1"
    common = ["--trials", "4", "--simulator", "analytic", "--executor", "serial"]
    code, _, stderr = _sweep(out, "--noise-pos", "1e-5", "--poses", "20", *common)
    assert code == 0, stderr
    before = _contents(out)
    assert sorted(before) == ["sweep.csv", "sweep.journal.jsonl", "sweep.json", "sweep.rrd"]
    code, stdout, stderr = _sweep(out, "--noise-pos", "0.012", "--poses", "8", *common, "--restart")
    assert code == 2 and stdout == ""
    line = _error_line(stderr)
    assert line.startswith(
        "error: sweep trial at --noise-pos 0.012 m (level 1 of 1), 8 poses, draw 1, trial 1 "
        "of 4, estimator paper, validation: "
    )
    assert line.endswith(
        f"; {HINT}; the earlier sweep's sweep.json, sweep.csv, sweep.rrd in {out} are kept "
        "unchanged (the previous configuration's, named in its sweep.json, not this command's)"
    )
    # Failed on its first trial: its journal is gone with the old one; the outputs are intact.
    after = _contents(out)
    assert after == {k: v for k, v in before.items() if k != "sweep.journal.jsonl"}


def test_a_recording_that_fails_replaces_no_output(tmp_path: Path) -> None:
    config = SweepConfig(sigma_positions=(1e-6,), trials=2, poses=(20,), simulator="analytic")
    run_sweep(config, tmp_path, SerialExecutor(), record=_fake_record)
    before = _contents(tmp_path)
    other = SweepConfig(sigma_positions=(1e-5,), trials=2, poses=(20,), simulator="analytic")

    def failing_record(path: Path, config: SweepConfig, rows: list[dict[str, Any]]) -> None:
        path.write_text("half a recording\n")
        raise ConvergenceError("the recorder failed")

    with pytest.raises(ConvergenceError, match="the recorder failed; the earlier sweep's"):
        run_sweep(other, tmp_path, SerialExecutor(), record=failing_record, restart=True)
    after = _contents(tmp_path)
    # The outputs are the old ones, no temporary is left; the journal holds the new trials.
    assert sorted(after) == sorted(before)
    assert {k: v for k, v in after.items() if k != "sweep.journal.jsonl"} == {
        k: v for k, v in before.items() if k != "sweep.journal.jsonl"
    }
    assert len(after["sweep.journal.jsonl"].splitlines()) == 3  # header and two trials


def test_a_refused_executor_creates_no_folder(tmp_path: Path) -> None:
    out = tmp_path / "fresh"
    code, stdout, stderr = _sweep(out, "--noise-pos", "1e-6", "--trials", "2", "--poses", "20",
                                  "--executor", "dask")  # fmt: skip
    assert code == 2 and stdout == ""
    assert stderr == (
        "error: --executor dask: needs the scheduler address; give it with --dask ADDRESS\n"
    )
    assert list(tmp_path.iterdir()) == []
