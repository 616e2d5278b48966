"""The toolchain as CI and a fresh clone get it: the locked environment, the README's command."""

from __future__ import annotations

import importlib.metadata
import os
import re
import sys
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]


def _lock(dev: ModuleType) -> Path:
    """The lock under test: the candidate of `dev.py lock` while it runs, else the tracked one."""
    candidate = os.environ.get(dev.LOCK_ENV)
    return Path(candidate) if candidate else REPO / "constraints.txt"


def test_the_running_environment_holds_exactly_the_locked_versions(dev: ModuleType) -> None:
    in_dev_venv = Path(sys.prefix).resolve() == (REPO / ".venv").resolve()
    if dev.LOCK_ENV not in os.environ and not in_dev_venv:
        pytest.skip("not dev.py's environment (run the suite with python3 dev.py test)")
    lock = _lock(dev)
    installed = {d.metadata["Name"]: d.version for d in importlib.metadata.distributions()}
    assert dev.lock_mismatches(installed, dev.read_lock(lock)) == []
    # The tools whose releases have turned main red before are locked, not merely present.
    pins = dev.read_lock(lock)
    for tool in ("mypy", "ruff", "pytest", "numpy", "scipy", "mujoco", "rerun-sdk", "numba"):
        assert pins[tool] == importlib.metadata.version(tool)


def test_ci_runs_exactly_the_readme_test_command() -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    quick_start = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", quick_start, re.S)
    assert block is not None
    commands = [line.split("#", 1)[0].strip() for line in block.group(1).splitlines()]
    (test_command,) = [c for c in commands if " test" in c]
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert [line for line in ci if line and not line.startswith(("#", "set ", "cd "))] == [
        test_command
    ]


def test_the_lock_pins_every_package_exactly(dev: ModuleType) -> None:
    pins = dev.read_lock(_lock(dev))
    # The installer and the build back end are locked too: dev.py installs them first.
    assert {"pip", "setuptools"} <= pins.keys()
    assert all(re.fullmatch(r"[0-9][0-9A-Za-z.+!-]*", v) for v in pins.values())
