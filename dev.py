#!/usr/bin/env python3
"""Set up the project's virtual environment and run its jobs (standard library only).

    python3 dev.py run  [ARGS...]   # set up, then the main job: python -m bench run ARGS
    python3 dev.py test [ARGS...]   # set up, then ruff, mypy and the pytest suite (ARGS to pytest)
    python3 dev.py test --quick [ARGS...]   # the same without the tests marked slow

`test` runs every test, the slow ones included (@pytest.mark.slow: the long Monte Carlo
and end-to-end runs); that is what CI runs (.ci/run). `--quick` passes `-m "not slow"`
to pytest, for the edit-test loop of development; ruff and mypy still run in full.

The environment lives in `.venv/` at the repository root and is refreshed whenever
`pyproject.toml` changes, so a fresh clone needs nothing but Python >= 3.11.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
STAMP = VENV / ".installed-pyproject-sha256"


def _venv_python() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def _ensure_env() -> Path:
    """Create `.venv/` and install the project with its test extra when out of date."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    python = _venv_python()
    if python.exists() and STAMP.exists() and STAMP.read_text().strip() == digest:
        return python
    if not python.exists():
        print(f"dev.py: creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    print("dev.py: installing the project and its test tools into .venv", flush=True)
    pip = [str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "-e", f"{ROOT}[test]"], check=True, cwd=ROOT)
    STAMP.write_text(digest + "\n")
    return python


def _run(cmd: list[str], env: dict[str, str] | None = None) -> int:
    print("dev.py: $ " + " ".join(cmd[2:] if cmd[1] == "-m" else cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("run", "test"):
        print("usage: python3 dev.py run|test [--quick] [ARGS...]", file=sys.stderr)
        return 2
    python = str(_ensure_env())
    job, rest = argv[0], argv[1:]
    if job == "run":
        return _run([python, "-m", "bench", "run", *rest])
    # The tests' matrices are small (at most a few hundred rows): BLAS threads only
    # oversubscribe the cores that the tests' process pools and Dask workers also use.
    test_env = {**os.environ, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    if "--quick" in rest:
        rest = ["-m", "not slow", *[arg for arg in rest if arg != "--quick"]]
    steps = [
        [python, "-m", "ruff", "check", "."],
        [python, "-m", "ruff", "format", "--check", "."],
        [python, "-m", "mypy"],
        [python, "-m", "pytest", *rest],
    ]
    for step in steps:
        code = _run(step, test_env)
        if code != 0:
            return code
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
