"""dev.py, the README's entry point: its set-up and job logic, without network or install.

dev.py is loaded from the repository root as a module; its `subprocess` and `venv` are
replaced by recorders and its paths (ROOT, VENV, STAMP) point into a temporary folder.
"""

from __future__ import annotations

import hashlib
import importlib.util
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load_dev() -> ModuleType:
    spec = importlib.util.spec_from_file_location("dev_under_test", REPO / "dev.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass
class Machine:
    """The outside world dev.py talks to: processes run and virtual environments created."""

    root: Path
    dev: ModuleType
    codes: Callable[[list[str]], int] = lambda cmd: 0
    calls: list[dict[str, Any]] = field(default_factory=list)
    created: list[tuple[dict[str, Any], Path]] = field(default_factory=list)

    @property
    def python(self) -> str:
        return str(self.dev._venv_python())

    def run(
        self, cmd: Sequence[str], check: bool = False, cwd: Path | None = None, env: Any = None
    ) -> subprocess.CompletedProcess[bytes]:
        self.calls.append({"cmd": list(cmd), "check": check, "cwd": cwd, "env": env})
        code = self.codes(list(cmd))
        if check and code != 0:
            raise subprocess.CalledProcessError(code, list(cmd))
        return subprocess.CompletedProcess(list(cmd), code)

    def env_builder(self, **options: Any) -> SimpleNamespace:
        def create(path: Path) -> None:
            self.created.append((options, Path(path)))
            # What venv creates that dev.py relies on: the interpreter.
            python = Path(self.python)
            python.parent.mkdir(parents=True)
            python.write_text("")

        return SimpleNamespace(create=create)

    def commands(self) -> list[list[str]]:
        return [c["cmd"] for c in self.calls]

    def installs(self) -> list[list[str]]:
        return [c for c in self.commands() if c[1:4] == ["-m", "pip", "install"]]

    def digest(self) -> str:
        return hashlib.sha256((self.root / "pyproject.toml").read_bytes()).hexdigest()


@pytest.fixture
def machine(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Machine:
    dev = _load_dev()
    m = Machine(tmp_path, dev)
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "x"\n')
    monkeypatch.setattr(dev, "ROOT", tmp_path)
    monkeypatch.setattr(dev, "VENV", tmp_path / ".venv")
    monkeypatch.setattr(dev, "STAMP", tmp_path / ".venv" / ".installed-pyproject-sha256")
    monkeypatch.setattr(dev, "subprocess", SimpleNamespace(run=m.run))
    monkeypatch.setattr(dev, "venv", SimpleNamespace(EnvBuilder=m.env_builder))
    return m


def test_a_fresh_folder_creates_the_venv_installs_once_and_stamps(machine: Machine) -> None:
    assert machine.dev.main(["run"]) == 0
    assert machine.created == [({"with_pip": True}, machine.root / ".venv")]
    (install,) = machine.installs()
    assert install[0] == machine.python
    assert install[-2:] == ["-e", f"{machine.root}[test]"]
    first = machine.calls[0]
    assert first["cmd"] == install and first["check"] is True and first["cwd"] == machine.root
    assert machine.commands() == [install, [machine.python, "-m", "bench", "run"]]
    stamp = machine.root / ".venv" / ".installed-pyproject-sha256"
    assert stamp.read_text().strip() == machine.digest()


def test_a_matching_stamp_skips_the_install(machine: Machine) -> None:
    assert machine.dev.main(["run"]) == 0
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.created) == 1
    assert machine.installs() == []
    assert machine.commands() == [[machine.python, "-m", "bench", "run"]]


def test_a_changed_pyproject_reinstalls_into_the_existing_venv(machine: Machine) -> None:
    assert machine.dev.main(["run"]) == 0
    (machine.root / "pyproject.toml").write_text('[project]\nname = "x"\nversion = "2"\n')
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.created) == 1  # the venv is kept, only the install is redone
    assert len(machine.installs()) == 1
    stamp = machine.root / ".venv" / ".installed-pyproject-sha256"
    assert stamp.read_text().strip() == machine.digest()


def test_a_failed_install_leaves_no_stamp_so_the_next_call_retries(machine: Machine) -> None:
    machine.codes = lambda cmd: 1 if "pip" in cmd else 0
    with pytest.raises(subprocess.CalledProcessError):
        machine.dev.main(["run"])
    assert not (machine.root / ".venv" / ".installed-pyproject-sha256").exists()
    machine.codes = lambda cmd: 0
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.installs()) == 1 and len(machine.created) == 1


def test_run_passes_its_arguments_to_bench_run_and_returns_its_code(machine: Machine) -> None:
    machine.codes = lambda cmd: 3 if cmd[2:4] == ["bench", "run"] else 0
    assert machine.dev.main(["run", "--seed", "4", "--poses", "30"]) == 3
    last = machine.calls[-1]
    assert last["cmd"] == [machine.python, "-m", "bench", "run", "--seed", "4", "--poses", "30"]
    assert last["cwd"] == machine.root


TEST_STEPS = [
    ["ruff", "check", "."],
    ["ruff", "format", "--check", "."],
    ["mypy"],
    ["pytest", "-k", "fast"],
]


def test_test_runs_lint_format_types_and_pytest_in_order(
    machine: Machine, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("DEV_TEST_MARKER", "kept")
    assert machine.dev.main(["test", "-k", "fast"]) == 0
    steps = machine.calls[len(machine.installs()) :]
    assert [c["cmd"] for c in steps] == [[machine.python, "-m", *s] for s in TEST_STEPS]
    for call in steps:
        assert call["cwd"] == machine.root
        # One BLAS thread by default (see dev.py), the rest of the environment passed on.
        assert call["env"]["OPENBLAS_NUM_THREADS"] == "1"
        assert call["env"]["DEV_TEST_MARKER"] == "kept"


def test_test_keeps_a_blas_thread_count_the_caller_chose(
    machine: Machine, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    assert machine.dev.main(["test"]) == 0
    assert machine.calls[-1]["cmd"] == [machine.python, "-m", "pytest"]
    assert machine.calls[-1]["env"]["OPENBLAS_NUM_THREADS"] == "2"


@pytest.mark.parametrize("failing", range(len(TEST_STEPS)))
def test_test_stops_at_the_first_failure_and_returns_its_code(
    machine: Machine, failing: int
) -> None:
    bad = [machine.python, "-m", *TEST_STEPS[failing]]
    machine.codes = lambda cmd: 5 if cmd == bad else 0
    assert machine.dev.main(["test", "-k", "fast"]) == 5
    steps = machine.commands()[len(machine.installs()) :]
    assert steps == [[machine.python, "-m", *s] for s in TEST_STEPS[: failing + 1]]


@pytest.mark.parametrize(
    ("argv", "pytest_args"),
    [
        (["test", "--quick"], ["-m", "not slow"]),
        (["test", "--quick", "-k", "fast"], ["-m", "not slow", "-k", "fast"]),
        (["test", "-x", "--quick"], ["-m", "not slow", "-x"]),
    ],
)
def test_quick_deselects_the_slow_tests_and_keeps_the_other_arguments(
    machine: Machine, argv: list[str], pytest_args: list[str]
) -> None:
    assert machine.dev.main(argv) == 0
    steps = machine.commands()[len(machine.installs()) :]
    # Lint, format and types in full; only pytest is told to skip the slow marker.
    assert steps[:3] == [[machine.python, "-m", *s] for s in TEST_STEPS[:3]]
    assert steps[3] == [machine.python, "-m", "pytest", *pytest_args]


def test_without_quick_every_test_runs_the_slow_ones_too(machine: Machine) -> None:
    assert machine.dev.main(["test"]) == 0
    assert machine.commands()[-1] == [machine.python, "-m", "pytest"]


@pytest.mark.parametrize("argv", [[], ["build"], ["--help"]])
def test_no_or_unknown_job_prints_usage_and_returns_2(
    machine: Machine, argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    assert machine.dev.main(argv) == 2
    assert "usage: python3 dev.py run|test [--quick]" in capsys.readouterr().err
    assert machine.calls == [] and machine.created == []
