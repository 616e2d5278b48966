#!/usr/bin/env python3
"""Set up the project's virtual environment from the lock and run its jobs (standard library only).

    python3 dev.py run  [ARGS...]   # set up, then the main job: python -m bench run ARGS
    python3 dev.py test [ARGS...]   # set up, then ruff, mypy and the pytest suite (ARGS to pytest)
    python3 dev.py test --quick [ARGS...]   # the same without the tests marked slow
    python3 dev.py lock             # refresh constraints.txt on purpose (see below)

`test` runs every test, the slow ones included (@pytest.mark.slow: the long Monte Carlo
and end-to-end runs); that is what CI runs (.ci/run). `--quick` passes `-m "not slow"`
to pytest, for the edit-test loop of development; ruff and mypy still run in full.

The environment lives in `.venv/` at the repository root. It is installed from
`constraints.txt`, a pip constraints file with the exact version of every package the
tests install (the tools, the libraries and everything they pull in, pip and setuptools
included), so a new release anywhere cannot change what a fresh clone gets. The library's
own ranges stay in pyproject.toml, for the package's users. Whenever `pyproject.toml` or
`constraints.txt` changes, `.venv/` is rebuilt from scratch (nothing unlocked lingers) and
the installed versions are compared with the lock.

`lock` resolves the newest versions the ranges allow into a scratch environment outside the
repository, runs the whole suite there, and writes `constraints.txt` only when it is green.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
LOCK = ROOT / "constraints.txt"
STAMP = VENV / ".installed-sha256"
# The project itself, installed editable from ROOT: not a locked distribution.
PROJECT = "hexbench"
# Set for the suite by `lock`: the candidate lock the environment under test was built from.
LOCK_ENV = "HEXBENCH_LOCK"

_INSTALLED = (
    "import importlib.metadata as m, json; "
    "print(json.dumps(sorted({d.metadata['Name']: d.version for d in m.distributions()}.items())))"
)


class SetupError(Exception):
    """The environment does not match the lock (a one-line message for the user)."""


def _venv_python(venv_dir: Path | None = None) -> Path:
    base = VENV if venv_dir is None else venv_dir
    return base / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def canonical(name: str) -> str:
    """A distribution name as pip compares names (PEP 503): `Jinja2` and `jinja2` are one."""
    return "-".join(name.replace("_", "-").replace(".", "-").lower().split("-"))


def read_lock(path: Path) -> dict[str, str]:
    """{canonical name: exact version} of a constraints file of `name==version` lines."""
    pins: dict[str, str] = {}
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        if not sep or not name.strip() or not version.strip():
            raise SetupError(f"{path}:{number}: not a `name==version` pin: {raw.strip()!r}")
        pins[canonical(name.strip())] = version.strip()
    return pins


def lock_mismatches(installed: dict[str, str], pins: dict[str, str]) -> list[str]:
    """What an environment holds beyond or beside its lock: one text per distribution.

    A locked package that is absent is fine (platform-specific dependencies of another
    machine); one installed but unlocked, or at another version, is not.
    """
    out = []
    for name, version in sorted(installed.items()):
        key = canonical(name)
        if key == PROJECT:
            continue
        if key not in pins:
            out.append(f"{name} {version} is not in the lock")
        elif pins[key] != version:
            out.append(f"{name} {version} installed, {pins[key]} locked")
    return out


def _digest() -> str:
    h = hashlib.sha256()
    for path in (ROOT / "pyproject.toml", LOCK):
        h.update(path.read_bytes())
    return h.hexdigest()


def _install(python: Path, lock: Path | None) -> None:
    """pip, setuptools, then the project with its test extra, pinned by `lock` (None: newest)."""
    pip = [str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    pinned = ["-c", str(lock)] if lock is not None else ["--upgrade"]
    subprocess.run([*pip, *pinned, "pip", "setuptools"], check=True, cwd=ROOT)
    # No build isolation: pip would fetch the newest setuptools to build the project itself,
    # whatever the lock says; the locked one is in the environment already.
    subprocess.run(
        [*pip, *pinned, "--no-build-isolation", "-e", f"{ROOT}[test]"], check=True, cwd=ROOT
    )


def _installed(python: Path) -> dict[str, str]:
    done = subprocess.run(
        [str(python), "-c", _INSTALLED], check=True, cwd=ROOT, capture_output=True, text=True
    )
    return dict(json.loads(done.stdout))


def _check_against_lock(python: Path, lock: Path) -> None:
    bad = lock_mismatches(_installed(python), read_lock(lock))
    if bad:
        raise SetupError(f"{VENV} does not match {lock.name}: " + "; ".join(bad))


def _ensure_env() -> Path:
    """Build `.venv/` from the lock when it is missing or out of date; its interpreter."""
    if not LOCK.exists():
        raise SetupError(
            f"{LOCK} is missing: restore it from git or make one (python3 dev.py lock)"
        )
    digest = _digest()
    python = _venv_python()
    if python.exists() and STAMP.exists() and STAMP.read_text().strip() == digest:
        return python
    if VENV.exists():
        print(f"dev.py: the lock or pyproject.toml changed: rebuilding {VENV}", flush=True)
        shutil.rmtree(VENV)
    print(f"dev.py: creating {VENV} from {LOCK.name}", flush=True)
    venv.EnvBuilder(with_pip=True).create(VENV)
    _install(python, LOCK)
    _check_against_lock(python, LOCK)
    STAMP.write_text(digest + "\n")
    return python


def _run(cmd: list[str], env: dict[str, str] | None = None) -> int:
    print("dev.py: $ " + " ".join(cmd[2:] if cmd[1] == "-m" else cmd), flush=True)
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def _suite(python: str, args: list[str], extra_env: dict[str, str] | None = None) -> int:
    """ruff, ruff format, mypy, pytest ARGS in order; the first non-zero code, else 0."""
    # The tests' matrices are small (at most a few hundred rows): BLAS threads only
    # oversubscribe the cores that the tests' process pools and Dask workers also use.
    env = {
        **os.environ,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1"),
        **(extra_env or {}),
    }
    if "--quick" in args:
        args = ["-m", "not slow", *[arg for arg in args if arg != "--quick"]]
    steps = [
        [python, "-m", "ruff", "check", "."],
        [python, "-m", "ruff", "format", "--check", "."],
        [python, "-m", "mypy"],
        [python, "-m", "pytest", *args],
    ]
    for step in steps:
        code = _run(step, env)
        if code != 0:
            return code
    return 0


def _lock_text(python: Path) -> str:
    """The constraints file of the environment of `python`: every distribution but the project."""
    pins = sorted(
        (canonical(name), version)
        for name, version in _installed(python).items()
        if canonical(name) != PROJECT
    )
    made_with = (
        f"{platform.python_implementation()} {platform.python_version()} on {sys.platform} "
        f"{platform.machine()}"
    )
    header = [
        "# The exact versions dev.py installs into .venv/ (a pip constraints file).",
        f"# Written by `python3 dev.py lock` on {time.strftime('%Y-%m-%d', time.gmtime())}"
        f" with {made_with},",
        "# after the whole suite passed with these versions. Refresh it with that command.",
    ]
    return "\n".join([*header, *(f"{name}=={version}" for name, version in pins)]) + "\n"


def _refresh_lock() -> int:
    """Resolve the newest versions, run the whole suite on them, write the lock when green."""
    scratch = Path(tempfile.mkdtemp(prefix="hexbench-lock-"))
    try:
        print(f"dev.py: resolving the newest versions into {scratch}", flush=True)
        venv.EnvBuilder(with_pip=True).create(scratch / "venv")
        python = _venv_python(scratch / "venv")
        _install(python, None)
        candidate = scratch / LOCK.name
        candidate.write_text(_lock_text(python), encoding="utf-8")
        code = _suite(str(python), [], {LOCK_ENV: str(candidate)})
        if code != 0:
            print(f"dev.py: the suite failed on the newest versions: {LOCK.name} unchanged")
            return code
        # Same folder, then rename: a stopped refresh never leaves half a lock.
        partial = LOCK.with_name(LOCK.name + ".tmp")
        shutil.copyfile(candidate, partial)
        partial.replace(LOCK)
        print(f"dev.py: {LOCK.name} written; the next job rebuilds {VENV} from it")
        return 0
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("run", "test", "lock"):
        print("usage: python3 dev.py run|test [--quick] [ARGS...] | lock", file=sys.stderr)
        return 2
    job, rest = argv[0], argv[1:]
    try:
        if job == "lock":
            return _refresh_lock()
        python = str(_ensure_env())
    except SetupError as exc:
        print(f"dev.py: error: {exc}", file=sys.stderr)
        return 2
    if job == "run":
        return _run([python, "-m", "bench", "run", *rest])
    return _suite(python, rest)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
