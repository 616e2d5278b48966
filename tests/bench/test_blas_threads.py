"""BLAS pools pinned to one thread in the bench's entry points and sweep workers.

Each check runs in a fresh interpreter without the thread-count variables (the test
suite itself runs with OPENBLAS_NUM_THREADS=1), and looks at every BLAS library loaded:
numpy's and scipy's wheels bundle one OpenBLAS each. The variables, when set, win.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from calib.threads import ENV_VARS

REPO = Path(__file__).resolve().parents[2]

_MAIN = """
import io, json, sys
{entry}
from threadpoolctl import threadpool_info
print(json.dumps([i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]))
"""
_POOL = """
import json
from bench.sweep.executors import LocalExecutor, SerialExecutor
from tests.blas_probe import blas_threads
if __name__ == "__main__":
    pool = LocalExecutor(2)
    try:
        out = [n for part in pool.map_unordered(blas_threads, [0, 1]) for n in part]
    finally:
        pool.close()
    out += [n for part in SerialExecutor().map_unordered(blas_threads, [0]) for n in part]
    print(json.dumps(out))
"""


def _threads(code: str, **env: str) -> list[int]:
    clean = {k: v for k, v in os.environ.items() if k not in ENV_VARS}
    proc = subprocess.run(
        [sys.executable, "-c", code],
        env={**clean, "PYTHONPATH": str(REPO), **env},
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    out: list[int] = json.loads(proc.stdout.splitlines()[-1])
    return out


def test_bench_and_mjcf_command_lines_pin_both_blas_libraries() -> None:
    bench = "from bench.cli import main\nmain(['run', '--help'], io.StringIO(), io.StringIO())"
    counts = _threads(_MAIN.format(entry=bench))
    assert len(counts) == 2 and counts == [1, 1]  # numpy's and scipy's OpenBLAS
    mjcf = (
        "from mjcf.__main__ import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    )
    assert set(_threads(_MAIN.format(entry=mjcf))) == {1}


def test_sweep_workers_and_the_serial_path_pin_unless_the_user_says_otherwise() -> None:
    assert set(_threads(_POOL)) == {1}
    assert set(_threads(_POOL, OPENBLAS_NUM_THREADS="2")) == {2}
