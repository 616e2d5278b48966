"""The noise sweep (bench.sweep): determinism across executors, resume, the simulated scene.

The statistics (the efficient estimator attains the bound, the paper's method does
not) are in tests/bench_sweep/test_efficient_attains_bound.py.
"""

from __future__ import annotations

import io
import json
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main as bench_main
from bench.sweep.executors import LocalExecutor, SerialExecutor, start_method
from bench.sweep.experiment import SweepConfig, make_scene, run_sweep
from calib.errors import InputError
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import quat_to_matrix

REPO = Path(__file__).resolve().parents[2]
SMALL = SweepConfig(sigma_positions=(1e-6, 1e-5), trials=3, poses=(30,), simulator="analytic")


def files(folder: Path) -> tuple[bytes, bytes]:
    return (folder / "sweep.csv").read_bytes(), (folder / "sweep.json").read_bytes()


def test_identical_tables_serial_all_local_cores_and_a_dask_cluster(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    distributed = pytest.importorskip("distributed")
    # distributed's nanny writes pre-spawn-environ into this process's os.environ and
    # never restores it: set it through monkeypatch so it is undone after the test.
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    dask = pytest.importorskip("dask")
    serial = run_sweep(SMALL, tmp_path / "serial", SerialExecutor(), chunk=1)
    assert serial.rows is not None and len(serial.rows) == 4
    local = LocalExecutor()  # all local cores, the CLI's default
    try:
        run_sweep(SMALL, tmp_path / "local", local, chunk=2)
    finally:
        local.close()
    # Process workers reached through the scheduler address, as on a real cluster, via the
    # CLI. Workers must import the project: PYTHONPATH is set before they spawn, so this
    # holds whether or not the project is installed in the interpreter.
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ.PYTHONPATH": str(REPO)}),
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
    ):
        out, err = io.StringIO(), io.StringIO()
        argv = [
            *("sweep", "--out", str(tmp_path / "dask"), "--noise-pos", "1e-6,1e-5"),
            *("--trials", "3", "--poses", "30", "--simulator", "analytic", "--chunk", "3"),
            *("--dask", cluster.scheduler_address),
        ]
        assert bench_main(argv, out, err) == 0, err.getvalue()
        assert "on dask x2" in out.getvalue()
    ref = files(tmp_path / "serial")
    assert files(tmp_path / "local") == ref
    assert files(tmp_path / "dask") == ref


class _CrashError(Exception):
    pass


class _CrashErroringProgress:
    """Raises inside the run after `after` finished trials: an interruption."""

    def __init__(self, after: int) -> None:
        self.after, self.done = after, 0

    def start(self, label: str, total: int) -> None:
        pass

    def advance(self, count: int = 1) -> None:
        self.done += count
        if self.done >= self.after:
            raise _CrashError

    def finish(self, message: str = "") -> None:
        pass


def test_interrupted_sweep_resumes_and_matches_an_uninterrupted_one(tmp_path: Path) -> None:
    run_sweep(SMALL, tmp_path / "ref", SerialExecutor())
    out = tmp_path / "resumed"
    with pytest.raises(_CrashError):
        run_sweep(SMALL, out, SerialExecutor(), _CrashErroringProgress(2), chunk=1)
    assert not (out / "sweep.csv").exists() and not (out / "sweep.json").exists()
    journal = out / "sweep.journal.jsonl"
    assert len(journal.read_text().splitlines()) == 1 + 2
    stopped = run_sweep(SMALL, out, SerialExecutor(), chunk=1, stop_after=1)
    assert stopped.rows is None and stopped.resumed == 2 and stopped.ran == 1
    # A torn final line (crash mid-write) is dropped and that trial redone.
    with open(journal, "a", encoding="utf-8") as fh:
        fh.write('{"key": [0, 1, 0')
    final = run_sweep(SMALL, out, SerialExecutor(), chunk=2)
    assert final.resumed == 3 and final.ran == 3
    assert files(out) == files(tmp_path / "ref")
    again = run_sweep(SMALL, out, SerialExecutor())
    assert again.ran == 0 and files(out) == files(tmp_path / "ref")


def _square(x: int) -> int:
    return x * x


def test_the_local_executor_computes_here_too_and_forks_only_without_other_threads() -> None:
    """Results as serial whichever process computed them; a Python thread of the caller's
    (a Dask client, a recording stream) makes the pool spawn instead of fork."""
    pool = LocalExecutor(2)
    try:
        assert sorted(pool.map_unordered(_square, range(20))) == [x * x for x in range(20)]
        assert list(pool.map_unordered(_square, [3])) == [9]  # one task: this process
    finally:
        pool.close()
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert start_method() == "spawn"
    finally:
        stop.set()
        other.join()
    if threading.active_count() == 1:
        assert start_method() == ("fork" if sys.platform.startswith("linux") else "spawn")


def test_journal_of_another_configuration_is_refused(tmp_path: Path) -> None:
    run_sweep(SMALL, tmp_path, SerialExecutor(), stop_after=1)
    other = SweepConfig(sigma_positions=(1e-6,), trials=3, poses=(30,), simulator="analytic")
    with pytest.raises(InputError, match="another sweep configuration"):
        run_sweep(other, tmp_path, SerialExecutor())


def test_mujoco_scene_matches_the_true_kinematics() -> None:
    config = SweepConfig(sigma_positions=(1e-6,), poses=(8,), validation_poses=2)
    scene = make_scene(config, 0, 0)
    q = inverse_kinematics(scene.true, scene.positions, quat_to_matrix(scene.quaternions))
    # Settled to the session's 1e-13 m criterion; the tracker sensor reads the settled pose.
    assert np.max(np.abs(scene.encoders - q)) <= 1e-12


def test_cli_writes_the_outputs_and_refuses_bad_input(tmp_path: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    args = [
        *("sweep", "--out", str(tmp_path), "--noise-pos-range", "1e-6", "1e-5", "2"),
        *("--trials", "2", "--poses", "30", "--simulator", "analytic", "--executor", "serial"),
    ]
    assert bench_main(args, out, err) == 0
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["estimator"] for r in doc["rows"]] == ["paper", "gls"] * 2
    assert "trials/s" in out.getvalue()
    bad = ["sweep", "--out", str(tmp_path / "b"), "--noise-pos=-1e-6", "--executor", "serial"]
    err = io.StringIO()
    assert bench_main(bad, io.StringIO(), err) == 2
    assert err.getvalue() == "error: --noise-pos: need positive values, got -1e-06\n"
    assert not (tmp_path / "b" / "sweep.csv").exists()
    err = io.StringIO()
    zero = ["sweep", "--out", str(tmp_path / "z"), "--noise-pos", "1e-6", "--trials", "0"]
    assert bench_main(zero, io.StringIO(), err) == 2
    assert err.getvalue() == "error: --trials: must be a whole number >= 1, got 0\n"
    assert not (tmp_path / "z").exists()


def test_ctrl_c_keeps_finished_trials_and_the_same_command_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bench.sweep.cli
    from bench.common.progress import Progress

    class _CtrlCAfterTwo(Progress):
        def advance(self, count: int = 1) -> None:
            super().advance(count)
            self.seen = getattr(self, "seen", 0) + count
            if self.seen >= 2:
                raise KeyboardInterrupt

    argv = [
        *("sweep", "--noise-pos", "1e-6,1e-5", "--trials", "3", "--poses", "30"),
        *("--simulator", "analytic", "--executor", "serial", "--chunk", "1"),
    ]
    assert bench_main([*argv, "--out", str(tmp_path / "ref")], io.StringIO(), io.StringIO()) == 0
    out = tmp_path / "cut"
    with monkeypatch.context() as patch:
        patch.setattr(bench.sweep.cli, "Progress", _CtrlCAfterTwo)
        err = io.StringIO()
        assert bench_main([*argv, "--out", str(out)], io.StringIO(), err) == 130
    assert "run the same command again to resume" in err.getvalue()
    assert not (out / "sweep.csv").exists()
    stdout = io.StringIO()
    assert bench_main([*argv, "--out", str(out)], stdout, io.StringIO()) == 0
    assert "(2 resumed from the journal)" in stdout.getvalue()
    assert files(out) == files(tmp_path / "ref")
