"""One probe per output, the sweep's console table beside its statistics, the validation
progress counts what it says."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import pytest

from bench.common.outputs import Output, check_outputs
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from bench.sweep.config import SweepConfig
from bench.sweep.executors import SerialExecutor
from bench.sweep.experiment import run_sweep
from bench.sweep.table import format_table


def test_each_output_is_probed_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str | None] = []
    real = tempfile.mkstemp

    def counting(*args: Any, **kwargs: Any) -> tuple[int, str]:
        calls.append(kwargs.get("dir"))
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", counting)
    outputs = [Output("--a", tmp_path / "a.json"), Output("--b", tmp_path / "b.csv")]
    check_outputs(outputs)
    assert len(calls) == 2 and list(tmp_path.iterdir()) == []


def _no_record(path: Path, config: SweepConfig, rows: list[dict[str, Any]]) -> None:
    path.write_text("")


def test_the_sweep_console_table_is_formatted_from_its_rows(tmp_path: Path) -> None:
    config = SweepConfig(sigma_positions=(1e-5,), trials=2, poses=(20,), simulator="analytic")
    outcome = run_sweep(config, tmp_path, SerialExecutor(), record=_no_record)
    assert outcome.rows is not None
    lines = format_table(outcome.rows).splitlines()
    assert lines[0].split()[:3] == ["poses", "sigma_p", "um"]
    assert [line.split()[2] for line in lines[1:]] == ["paper", "gls"]
    assert format_table([]) == lines[0]


class _Labels:
    def __init__(self) -> None:
        self.tasks: list[tuple[str, int]] = []

    def start(self, label: str, total: int) -> None:
        self.tasks.append((label, total))

    def advance(self, count: int = 1) -> None:
        pass

    def finish(self, message: str = "") -> None:
        pass


def test_the_validation_progress_says_it_counts_both_models() -> None:
    labels = _Labels()
    config = RunConfig(poses=20, validation=10, noise_pos=1e-5, recording=None)
    run_experiment(config, labels)
    assert ("validating on the bench, 10 poses x 2 models", 20) in labels.tasks
    assert ("measuring calibration poses", 20) in labels.tasks
