"""`bench sweep`'s output folder, its journal across commands, and its pool workers
when the sweep is killed."""

from __future__ import annotations

import io
import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import main
from bench.sweep.config import SweepConfig
from bench.sweep.executors import SerialExecutor
from bench.sweep.experiment import run_sweep

REPO = Path(__file__).resolve().parents[2]
SMALL = ["--trials", "2", "--poses", "30", "--simulator", "analytic", "--executor", "serial"]


def _sweep(out: Path | str, *extra: str) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    code = main(["sweep", "--out", str(out), "--noise-pos", "1e-6", *SMALL, *extra], stdout, stderr)
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("{tmp}/file", "--out {tmp}/file: is a file, not a folder; give a folder"),
        ("", "--out: empty path; give a folder"),
        ("/proc/x", "--out /proc/x: cannot create the folder"),
    ],
)
def test_a_bad_out_is_one_line_before_any_work(tmp_path: Path, out: str, message: str) -> None:
    (tmp_path / "file").write_text("mine\n")
    code, stdout, stderr = _sweep(out.format(tmp=tmp_path))
    assert code == 2 and stdout == ""
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {message.format(tmp=tmp_path)}")
    assert (tmp_path / "file").read_text() == "mine\n"


def test_a_journal_of_another_command_says_how_to_start_afresh(tmp_path: Path) -> None:
    first = SweepConfig(sigma_positions=(1e-5,), trials=2, poses=(30,), simulator="analytic")
    run_sweep(first, tmp_path, SerialExecutor(), stop_after=1)
    code, _, stderr = _sweep(tmp_path)
    assert code == 2
    assert "holds the finished trials of another sweep configuration" in stderr
    assert "add --restart to discard it and start afresh" in stderr
    code, stdout, _ = _sweep(tmp_path, "--restart")
    assert code == 0 and "(0 resumed from the journal)" in stdout
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["config"]["sigma_positions"] == [1e-6]


def test_a_journal_without_finished_trials_blocks_nothing(tmp_path: Path) -> None:
    # A sweep that failed before its first trial leaves only the journal's header.
    first = SweepConfig(sigma_positions=(1e-5,), trials=2, poses=(30,), simulator="analytic")
    run_sweep(first, tmp_path, SerialExecutor(), stop_after=1)
    path = tmp_path / "sweep.journal.jsonl"
    path.write_text(path.read_text().splitlines()[0] + "\n")
    code, _, stderr = _sweep(tmp_path)
    assert code == 0, stderr


_PARENT = """
import sys
from bench.sweep.executors import LocalExecutor
ex = LocalExecutor(2)  # its worker starts when the executor is built
pids = list(ex._pool._processes)
print(pids[0], flush=True)
sys.stdin.read()
"""


@pytest.mark.skipif(not hasattr(os, "pidfd_open"), reason="needs pidfd_open (Linux)")
def test_pool_workers_end_with_a_killed_parent() -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT],
        cwd=REPO,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    worker = int(parent.stdout.readline())
    fd = os.pidfd_open(worker)
    ready: list[int] = []
    try:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        # The pidfd turns readable when the worker exits; the bound only ends a failing
        # test (a lingering worker ran for minutes before the fix).
        ready, _, _ = select.select([fd], [], [], 60.0)
        assert ready, f"pool worker {worker} outlived its killed parent"
    finally:
        os.close(fd)
        if not ready:
            os.kill(worker, signal.SIGKILL)


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"\xff\xfe", "not a sweep journal (byte 0 is not UTF-8 text)"),
        (b"garbage\n", "not a sweep journal (unreadable header)"),
        (b"garbage", "not a sweep journal (unreadable header)"),
        (b'{"journal": 99}\n', "not a sweep journal of version 1"),
    ],
)
def test_a_file_that_is_not_a_journal_is_one_line_with_the_restart_hint(
    tmp_path: Path, content: bytes, problem: str
) -> None:
    path = tmp_path / "sweep.journal.jsonl"
    path.write_bytes(content)
    code, stdout, stderr = _sweep(tmp_path)
    assert code == 2 and stdout == ""
    assert stderr == (
        f"error: {path}: {problem}; add --restart to discard it and start afresh, "
        "or choose another --out\n"
    )
    assert path.read_bytes() == content  # not replaced silently
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.journal.jsonl"]
    code, _, stderr = _sweep(tmp_path, "--restart")
    assert code == 0, stderr


def test_a_malformed_journal_record_says_how_to_start_afresh(tmp_path: Path) -> None:
    config = SweepConfig(sigma_positions=(1e-6,), trials=2, poses=(30,), simulator="analytic")
    run_sweep(config, tmp_path, SerialExecutor(), stop_after=1)
    path = tmp_path / "sweep.journal.jsonl"
    lines = path.read_text().splitlines()
    record = json.loads(lines[1])
    short = {**record["gls"], "error": [0.0], "z": [0.0]}  # well-formed, one parameter
    for broken in (
        {"key": [0, 0, 0]},
        {**record, "gls": {"error": [0.0]}},
        {**record, "gls": short},
    ):
        path.write_text("\n".join([lines[0], json.dumps(broken), lines[1]]) + "\n")
        code, stdout, stderr = _sweep(tmp_path)
        assert code == 2 and stdout == "" and stderr.count("\n") == 1
        assert stderr.startswith(f"error: {path}: line 2: malformed journal record")
        assert stderr.endswith(
            "add --restart to discard it and start afresh, or choose another --out\n"
        )
