"""A sweep that fails or is interrupted: the message names the trial, and nothing stale
or empty is left behind (review defects 4, 5, 6)."""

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
from calib.errors import ConvergenceError
from calib.methods import METHODS
from calib.result import IdentificationResult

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
    assert _error_line(stderr) == (
        "error: sweep trial at --noise-pos 1e-05 m (level 1 of 2), 20 poses, draw 1, trial 1 "
        "of 2, estimator gls, identification: identification did not converge in 50 "
        f"iterations; {HINT}"
    )
    assert list(tmp_path.iterdir()) == []  # the folder was the user's: kept, left empty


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


def test_an_interrupted_restart_leaves_no_output_of_the_old_sweep(tmp_path: Path) -> None:
    old = SweepConfig(sigma_positions=(1e-6,), trials=5, poses=(20,), simulator="analytic")
    run_sweep(old, tmp_path, SerialExecutor(), record=_fake_record)
    names = ["sweep.csv", "sweep.journal.jsonl", "sweep.json", "sweep.rrd"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names
    new = SweepConfig(sigma_positions=(1e-5, 1e-4), trials=40, poses=(30,), simulator="analytic")
    with pytest.raises(KeyboardInterrupt):
        run_sweep(
            new, tmp_path, SerialExecutor(), _InterruptAfter(4), record=_fake_record, restart=True
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.journal.jsonl"]
    header = json.loads((tmp_path / "sweep.journal.jsonl").read_text().splitlines()[0])
    assert header["digest"] == new.digest()
    # Interrupted before any trial finished: nothing is kept.
    with pytest.raises(KeyboardInterrupt):
        run_sweep(new, tmp_path / "b", SerialExecutor(), _InterruptAfter(0), record=_fake_record)
    assert not (tmp_path / "b").exists()


def test_a_refused_executor_creates_no_folder(tmp_path: Path) -> None:
    out = tmp_path / "fresh"
    code, stdout, stderr = _sweep(out, "--noise-pos", "1e-6", "--trials", "2", "--poses", "20",
                                  "--executor", "dask")  # fmt: skip
    assert code == 2 and stdout == ""
    assert stderr == (
        "error: --executor dask: needs the scheduler address; give it with --dask ADDRESS\n"
    )
    assert list(tmp_path.iterdir()) == []
