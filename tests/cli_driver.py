"""Run any of the project's commands in-process and see what it printed (for the tests of
bad input: exit code, stdout, stderr), and a small campaign to feed them."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np

from bench.cli import main as bench_main
from calib.cli.main import main as calib_main
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames
from calib.observations.poses import to_csv_text
from mjcf.__main__ import main as mjcf_main
from tests.tracker_data import campaign, perturbed, poses

NOISE = {"noise": {"sigma_position": 1e-5, "sigma_rotation": 5e-5, "sigma_encoder": 1e-6}}


def run(argv: list[str]) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of `python -m calib|bench|mjcf ARGV[1:]` (argv[0] the tool)."""
    tool, rest = argv[0], argv[1:]
    out, err = io.StringIO(), io.StringIO()
    if tool == "calib":
        code = calib_main(rest, out, err)
    elif tool == "bench":
        code = bench_main(rest, out, err)
    else:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = mjcf_main(rest)
            except SystemExit as exc:
                code = int(exc.code) if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def write_campaign(folder: Path, poses_n: int = 30, seed: int = 12) -> None:
    """n.json (nominal), m.csv with its m.meta.json (noise), and g.json: a result (model
    36, its parameter_std) made of the nominal, in `folder`."""
    rng = np.random.default_rng(seed)
    nominal = default_design()
    m = campaign(perturbed(nominal, 36, rng), Frames.identity(), *poses(nominal, poses_n, rng))
    write_design(nominal, folder / "n.json")
    (folder / "m.csv").write_text(to_csv_text(m))
    (folder / "m.meta.json").write_text(json.dumps(NOISE))
    result = {**design_to_dict(nominal), "model": 36, "parameter_std": [1e-5] * 36}
    (folder / "g.json").write_text(json.dumps(result))


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every file (relative name -> bytes) and folder (-> None) under `folder`: nothing
    written, nothing changed, no folder made. Links and pipes are named, not read."""
    return {
        str(p.relative_to(folder)): p.read_bytes() if p.is_file() and not p.is_symlink() else None
        for p in sorted(folder.rglob("*"))
    }


def one_error_line(code: int, out: str, err: str, *needles: str) -> None:
    """Exit 2, nothing on stdout, one `error:` line on stderr holding every needle, no traceback."""
    assert code == 2, (code, out, err)
    assert out == "", out
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
