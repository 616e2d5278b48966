"""dev.py, the README's entry point: its set-up and job logic, without network or install.

dev.py is loaded from the repository root as a module (the `dev` fixture); its
`subprocess` and `venv` are replaced by recorders and its paths (ROOT, VENV, LOCK, STAMP)
point into a temporary folder.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import pytest


@dataclass
class Machine:
    """The outside world dev.py talks to: processes run and virtual environments created."""

    root: Path
    dev: ModuleType
    codes: Callable[[list[str]], int] = lambda cmd: 0
    calls: list[dict[str, Any]] = field(default_factory=list)
    created: list[tuple[dict[str, Any], Path]] = field(default_factory=list)
    # What the fake pip leaves in the venv: the locked pins and the project itself.
    installed: dict[str, str] = field(
        default_factory=lambda: {"numpy": "2.4.6", "Jinja2": "3.1.6", "hexbench": "0.1.0"}
    )

    @property
    def python(self) -> str:
        return str(self.dev._venv_python())

    def run(
        self,
        cmd: Sequence[str],
        check: bool = False,
        cwd: Path | None = None,
        env: Any = None,
        capture_output: bool = False,
        text: bool = False,
    ) -> subprocess.CompletedProcess[str]:
        self.calls.append({"cmd": list(cmd), "check": check, "cwd": cwd, "env": env})
        code = self.codes(list(cmd))
        if check and code != 0:
            raise subprocess.CalledProcessError(code, list(cmd))
        # The one query dev.py reads the output of: the environment's distributions.
        out = json.dumps(sorted(self.installed.items())) if cmd[1] == "-c" else ""
        return subprocess.CompletedProcess(list(cmd), code, stdout=out)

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

    def setup_calls(self) -> int:
        """How many calls the set-up made (installs and the lock check), before the job."""
        return sum(1 for c in self.commands() if c[1:4] == ["-m", "pip", "install"] or c[1] == "-c")

    def digest(self) -> str:
        files = (self.root / "pyproject.toml", self.root / "constraints.txt")
        return hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()


@pytest.fixture
def machine(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, dev: ModuleType) -> Machine:
    m = Machine(tmp_path, dev)
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "x"\n')
    (tmp_path / "constraints.txt").write_text("# a lock\nnumpy==2.4.6\njinja2==3.1.6\n")
    monkeypatch.setattr(dev, "ROOT", tmp_path)
    monkeypatch.setattr(dev, "VENV", tmp_path / ".venv")
    monkeypatch.setattr(dev, "LOCK", tmp_path / "constraints.txt")
    monkeypatch.setattr(dev, "STAMP", tmp_path / ".venv" / ".installed-sha256")
    monkeypatch.setattr(dev, "subprocess", SimpleNamespace(run=m.run))
    monkeypatch.setattr(dev, "venv", SimpleNamespace(EnvBuilder=m.env_builder))
    return m


def test_a_fresh_folder_creates_the_venv_installs_from_the_lock_and_stamps(
    machine: Machine,
) -> None:
    assert machine.dev.main(["run"]) == 0
    assert machine.created == [({"with_pip": True}, machine.root / ".venv")]
    tools, project = machine.installs()
    lock = ["-c", str(machine.root / "constraints.txt")]
    # The installer and the build back end first, pinned, then the project without build
    # isolation (an isolated build would fetch the newest setuptools whatever the lock says).
    assert tools[0] == machine.python and tools[-4:] == [*lock, "pip", "setuptools"]
    assert project[-5:] == [*lock, "--no-build-isolation", "-e", f"{machine.root}[test]"]
    for call in machine.calls[:2]:
        assert call["check"] is True and call["cwd"] == machine.root
    assert machine.commands()[-1] == [machine.python, "-m", "bench", "run"]
    stamp = machine.root / ".venv" / ".installed-sha256"
    assert stamp.read_text().strip() == machine.digest()


def test_a_matching_stamp_skips_the_install(machine: Machine) -> None:
    assert machine.dev.main(["run"]) == 0
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.created) == 1
    assert machine.installs() == []
    assert machine.commands() == [[machine.python, "-m", "bench", "run"]]


@pytest.mark.parametrize("changed", ["pyproject.toml", "constraints.txt"])
def test_a_changed_pyproject_or_lock_rebuilds_the_venv_from_scratch(
    machine: Machine, changed: str
) -> None:
    assert machine.dev.main(["run"]) == 0
    leftover = machine.root / ".venv" / "lib" / "unlocked.py"
    leftover.parent.mkdir(parents=True)
    leftover.write_text("")
    path = machine.root / changed
    path.write_text(path.read_text() + "# changed\n")
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.created) == 2  # a new venv: nothing of the old one lingers
    assert not leftover.exists()
    assert len(machine.installs()) == 2
    stamp = machine.root / ".venv" / ".installed-sha256"
    assert stamp.read_text().strip() == machine.digest()


def test_a_failed_install_leaves_no_stamp_so_the_next_call_retries(machine: Machine) -> None:
    machine.codes = lambda cmd: 1 if "pip" in cmd else 0
    with pytest.raises(subprocess.CalledProcessError):
        machine.dev.main(["run"])
    assert not (machine.root / ".venv" / ".installed-sha256").exists()
    machine.codes = lambda cmd: 0
    machine.calls.clear()
    assert machine.dev.main(["run"]) == 0
    assert len(machine.installs()) == 2 and len(machine.created) == 2


@pytest.mark.parametrize(
    ("installed", "message"),
    [
        ({"numpy": "2.5.0"}, "numpy 2.5.0 installed, 2.4.6 locked"),
        ({"numpy": "2.4.6", "mypy": "2.5.0"}, "mypy 2.5.0 is not in the lock"),
    ],
)
def test_an_environment_that_differs_from_the_lock_is_refused_without_a_stamp(
    machine: Machine,
    installed: dict[str, str],
    message: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    machine.installed = installed
    assert machine.dev.main(["test"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dev.py: error:" in err and message in err
    assert not (machine.root / ".venv" / ".installed-sha256").exists()
    assert not any(c[2:4] == ["pytest"] or c[2:3] == ["ruff"] for c in machine.commands())


def test_a_missing_lock_is_a_one_line_error(
    machine: Machine, capsys: pytest.CaptureFixture[str]
) -> None:
    (machine.root / "constraints.txt").unlink()
    assert machine.dev.main(["run"]) == 2
    assert "constraints.txt is missing" in capsys.readouterr().err
    assert machine.calls == [] and machine.created == []


def test_lock_names_compare_as_pip_compares_them(machine: Machine, tmp_path: Path) -> None:
    lock = tmp_path / "some.txt"
    lock.write_text("# header\nJinja2==3.1.6\nmypy_extensions==1.2.0  # why\n\n")
    pins = machine.dev.read_lock(lock)
    assert pins == {"jinja2": "3.1.6", "mypy-extensions": "1.2.0"}
    installed = {"jinja2": "3.1.6", "Mypy.Extensions": "1.2.0", "hexbench": "0.1.0"}
    assert machine.dev.lock_mismatches(installed, pins) == []
    lock.write_text("numpy>=2\n")
    with pytest.raises(machine.dev.SetupError, match=r"some.txt:1: not a `name==version` pin"):
        machine.dev.read_lock(lock)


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
    steps = machine.calls[machine.setup_calls() :]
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
    steps = machine.commands()[machine.setup_calls() :]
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
    steps = machine.commands()[machine.setup_calls() :]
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
    assert "usage: python3 dev.py run|test [--quick] [ARGS...] | lock" in capsys.readouterr().err
    assert machine.calls == [] and machine.created == []


def test_lock_resolves_the_newest_runs_the_whole_suite_and_writes_the_lock_when_green(
    machine: Machine,
) -> None:
    machine.installed = {"numpy": "2.9.0", "Jinja2": "3.2.0", "hexbench": "0.1.0"}
    assert machine.dev.main(["lock"]) == 0
    (scratch_options, scratch), *_ = machine.created
    assert scratch_options == {"with_pip": True}
    assert not scratch.is_relative_to(machine.root)  # no second venv for ruff to lint
    installs = machine.installs()
    assert [c[-3:] for c in installs] == [
        ["--upgrade", "pip", "setuptools"],
        ["--no-build-isolation", "-e", f"{machine.root}[test]"],
    ]
    assert all("-c" not in c for c in installs)  # the newest, not the old lock
    suite = [c for c in machine.calls if c["cmd"][1] == "-m" and c["cmd"][2] != "pip"]
    assert [c["cmd"][2:] for c in suite] == [s for s in TEST_STEPS[:3]] + [["pytest"]]
    # The suite checks the environment against the candidate, not the old lock.
    assert all(c["env"][machine.dev.LOCK_ENV].endswith("constraints.txt") for c in suite)
    lock = (machine.root / "constraints.txt").read_text()
    assert lock.startswith("# ") and "hexbench" not in lock
    assert machine.dev.read_lock(machine.root / "constraints.txt") == {
        "jinja2": "3.2.0",
        "numpy": "2.9.0",
    }
    assert not scratch.exists()


def test_lock_keeps_the_old_lock_when_the_suite_fails(machine: Machine) -> None:
    before = (machine.root / "constraints.txt").read_text()
    machine.installed = {"numpy": "2.9.0"}
    machine.codes = lambda cmd: 1 if cmd[2:3] == ["mypy"] else 0
    assert machine.dev.main(["lock"]) == 1
    assert (machine.root / "constraints.txt").read_text() == before
    assert not any(c[2:3] == ["pytest"] for c in machine.commands())
