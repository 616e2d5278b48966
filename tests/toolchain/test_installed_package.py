"""The package as a user installs it: a wheel, non-editable, in a fresh venv, read-only.

The wheel is built from a copy of the sources (setuptools writes build/ and *.egg-info
beside them), installed with `--no-deps --no-index` into a new venv outside the repository
whose only view of the dependencies is a `.pth` line to this environment's site-packages
(the locked versions; no network). `pip check` then proves the wheel's own requirements
are met by them. The commands run with `python -I` from an empty folder: no repository
file on the path, no PYTHON* variable, no user site. The install is then made read-only
(a read-only bind mount for root, who ignores file modes; chmod otherwise), as a system
install is: numba must keep its compiled kernel elsewhere (its user cache).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from calib.mechanism.design import default_design
from calib.mechanism.fk import forward_kinematics

REPO = Path(__file__).resolve().parents[2]
SOURCES = ("pyproject.toml", "README.md", "calib", "bench", "mjcf")

pytestmark = pytest.mark.slow

TICK = """
import json
import numpy as np
from calib.mechanism import fk_kernel, fk_single
from calib.mechanism.design import default_design
fk = fk_single.SinglePoseFK(default_design())
p, R = fk.solve(np.full(6, 1e-3))
print(json.dumps({"module": fk_single.__file__, "compiled": fk_kernel.compiled(),
                  "cached": fk_kernel.cached(), "z": float(p[2])}))
"""


class Installed:
    """A fresh venv holding the wheel, and a way to run its Python in a clean environment."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.venv = root / "venv"
        self.home = root / "home"
        self.work = root / "work"
        self.python = self.venv / "bin" / "python"
        self.read_only = False

    def env(self, home: Path) -> dict[str, str]:
        # Only what a user's shell would have; no NUMBA_CACHE_DIR, no thread variables.
        return {"PATH": f"{self.venv / 'bin'}:/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8"}

    def run(self, *args: str, home: Path | None = None) -> subprocess.CompletedProcess[str]:
        cmd = [str(self.python), "-I", *args]
        if self.read_only and os.geteuid() == 0:
            # Root writes through file modes: mount the venv read-only in a private
            # mount namespace for this one command.
            venv_dir = str(self.venv)
            script = (
                f'mount --bind "{venv_dir}" "{venv_dir}" && '
                f'mount -o remount,ro,bind "{venv_dir}" "{venv_dir}" && exec "$@"'
            )
            cmd = ["unshare", "-rm", "sh", "-c", script, "sh", *cmd]
        return subprocess.run(
            cmd,
            cwd=self.work,
            env=self.env(self.home if home is None else home),
            capture_output=True,
            text=True,
            timeout=600,
        )


def _build_wheel(into: Path) -> Path:
    source = into / "source"
    source.mkdir()
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, source / name)
    dist = into / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "--disable-pip-version-check", "-w", str(dist), str(source)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    (wheel,) = dist.glob("hexbench-*.whl")
    return wheel


def _can_mount_read_only(probe: Path) -> bool:
    probe.mkdir()
    script = f'mount --bind "{probe}" "{probe}" && mount -o remount,ro,bind "{probe}" "{probe}"'
    try:
        done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True)
    except FileNotFoundError:
        return False
    return done.returncode == 0


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Installed]:
    root = tmp_path_factory.mktemp("installed")
    wheel = _build_wheel(root)
    site = Installed(root)
    site.home.mkdir()
    site.work.mkdir()
    venv.EnvBuilder(with_pip=True).create(site.venv)
    pip = [str(site.python), "-m", "pip", "--disable-pip-version-check", "-q"]
    # Without the caller's PYTHONPATH: pip would count the repository's editable install as
    # this venv's and install nothing.
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    subprocess.run([*pip, "install", "--no-deps", "--no-index", str(wheel)], check=True, env=clean)
    target = Path(
        subprocess.run(
            [str(site.python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True, capture_output=True, text=True,
        ).stdout.strip()
    )  # fmt: skip
    # The dependencies, at the locked versions of this environment (not its editable
    # project: a plain path line does not run that folder's own .pth hooks).
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (target / "hexbench-deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    yield site
    if site.read_only and os.geteuid() != 0:
        subprocess.run(["chmod", "-R", "u+w", str(site.venv)], check=False)


def test_the_wheel_declares_what_it_needs(installed: Installed) -> None:
    done = subprocess.run(
        [str(installed.python), "-m", "pip", "check"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_installed_commands_run_from_another_folder_on_a_read_only_install(
    installed: Installed, tmp_path: Path
) -> None:
    if os.geteuid() == 0 and not _can_mount_read_only(tmp_path / "probe"):
        pytest.skip("root without a mount namespace: the install cannot be made read-only")
    if os.geteuid() != 0:
        subprocess.run(["chmod", "-R", "a-w", str(installed.venv)], check=True)
    installed.read_only = True
    work = installed.work

    # Nothing of the repository on the path: the packages come from the venv.
    where = installed.run("-c", "import calib, bench, mjcf; print(calib.__file__)")
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(installed.venv)
    assert not Path(where.stdout.strip()).is_relative_to(REPO)

    run = installed.run("-m", "bench", "run", "--poses", "10", "--save", "rec/run.rrd")
    assert run.returncode == 0, run.stderr
    for name in ("run.rrd", "run.csv", "run.nominal.json", "run.result.json"):
        assert (work / "rec" / name).stat().st_size > 0

    identify = installed.run(
        "-m", "calib", "identify", "--nominal", "rec/run.nominal.json",
        "--measurements", "rec/run.csv", "--out", "again.json",
    )  # fmt: skip
    assert identify.returncode == 0, identify.stderr
    again = json.loads((work / "again.json").read_text())
    bench_result = json.loads((work / "rec" / "run.result.json").read_text())
    assert again["base_joints"] == bench_result["base_joints"]

    export = installed.run("-m", "mjcf", "export", "--out", "model", "--design", "again.json")
    assert export.returncode == 0, export.stderr
    assert {p.name for p in (work / "model").iterdir()} >= {"hexapod.xml", "scene.xml"}

    # The compiled kernel: its cache cannot go beside the read-only module, so numba
    # keeps it in the user's cache (and a second process loads it from there); with no
    # writable cache folder at all it compiles for the process alone.
    unwritable_home = Path("/proc/no-such-home")
    z_nominal = float(forward_kinematics(default_design(), np.full((1, 6), 1e-3)).positions[0, 2])
    for home, cached in ((installed.home, True), (installed.home, True), (unwritable_home, False)):
        tick = installed.run("-c", TICK, home=home)
        assert tick.returncode == 0, tick.stderr
        out = json.loads(tick.stdout)
        assert Path(out["module"]).is_relative_to(installed.venv)
        assert out["compiled"] is True and out["cached"] is cached
        assert abs(out["z"] - z_nominal) < 1e-9
    assert list((installed.home / ".cache").rglob("*.nbi")), "no numba cache in the user's cache"
    assert not list(installed.venv.rglob("*.nbi"))
