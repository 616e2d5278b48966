"""calib is pure mathematics laid out by concept: importing any of its modules loads
neither MuJoCo, Rerun, nor the bench or the MJCF builder (DESIGN.md's architecture), and
its layout keeps the concepts apart (subpackages, few top-level modules, small modules)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CALIB = ROOT / "calib"
FORBIDDEN = ("mujoco", "rerun", "bench", "mjcf")


def _modules() -> list[str]:
    """Every module of calib, subpackages included, as a dotted name."""
    names = []
    for path in sorted(CALIB.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_no_calib_module_imports_mujoco_rerun_bench_or_mjcf() -> None:
    modules = _modules()
    assert len(modules) > 50 and any(m.count(".") >= 2 for m in modules)
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert out.stdout.strip() == ""


def test_calib_is_laid_out_by_concept() -> None:
    top = sorted(p.name for p in CALIB.glob("*.py"))
    assert len(top) <= 15, top
    packages = sorted(p.parent.name for p in CALIB.glob("*/__init__.py"))
    assert len(packages) >= 5, packages
    long = {
        str(p.relative_to(ROOT)): n
        for p in CALIB.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > 400
    }
    assert long == {}
