"""The output rule in every calib command: a bad --out is one line before any work.

`identify`, `plan`, `register` and `validate` with an output that is a folder, empty,
in a folder that cannot take files (/proc) or an input: exit 2, one `error:` line,
nothing on stdout (no table printed before the failure), nothing new in the folder.
"""

from __future__ import annotations

import io
import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from calib.arguments import run_cli
from calib.cli.main import _build_parser, main
from calib.errors import InputError
from calib.files.atomic import check_output_path
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames
from calib.observations.poses import to_csv_text
from tests.tracker_data import campaign, perturbed, poses

PROC = Path("/proc/hexbench-out.json")


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    rng = np.random.default_rng(12)
    nominal = default_design()
    m = campaign(perturbed(nominal, 36, rng), Frames.identity(), *poses(nominal, 30, rng))
    write_design(nominal, tmp_path / "n.json")
    (tmp_path / "m.csv").write_text(to_csv_text(m))
    # A geometry result file for register / validate: the nominal in the result format.
    (tmp_path / "g.json").write_text(json.dumps({**design_to_dict(nominal), "model": 36}))
    monkeypatch.chdir(tmp_path)
    return tmp_path


COMMANDS = {
    "identify": ["identify", "--nominal", "n.json", "--measurements", "m.csv"],
    "plan": ["plan", "--nominal", "n.json", "--poses", "12"],
    "register": ["register", "--geometry", "g.json", "--measurements", "m.csv"],
    "validate": ["validate", "--geometry", "g.json", "--measurements", "m.csv"],
}
BAD = {
    "folder": (".", "is a directory"),
    "empty": ("", "empty path"),
    "proc": (str(PROC), "cannot write in /proc"),
    "input": ("m.csv", "input"),
    "sidecar": ("other.meta.json", "named like the metadata sidecar of other.csv"),
}
# The input each command reads that --out could overwrite.
INPUT = {"identify": "m.csv", "plan": "n.json", "register": "m.csv", "validate": "g.json"}


@pytest.mark.parametrize("bad", sorted(BAD))
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_bad_out_is_one_line_before_any_work(folder: Path, command: str, bad: str) -> None:
    out_path, message = (INPUT[command], "input") if bad == "input" else BAD[bad]
    before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    out, err = io.StringIO(), io.StringIO()
    code = main([*COMMANDS[command], "--out", out_path], out, err)
    assert code == 2, err.getvalue()
    assert out.getvalue() == ""
    assert err.getvalue().startswith("error: ") and err.getvalue().count("\n") == 1
    assert message in err.getvalue()
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == before


def test_a_folder_that_cannot_take_files_is_found_by_trying(tmp_path: Path) -> None:
    # Permission bits say yes to root everywhere; creating a file is the real test.
    with pytest.raises(InputError, match="cannot write in /proc"):
        check_output_path(PROC)
    assert check_output_path(tmp_path / "r.json") == tmp_path / "r.json"
    assert list(tmp_path.iterdir()) == []


def test_a_device_or_pipe_is_refused_and_a_link_written_through(folder: Path) -> None:
    # A FIFO stands in for /dev/null: the atomic rename would replace either with a file.
    fifo = folder / "pipe.json"
    os.mkfifo(fifo)
    out, err = io.StringIO(), io.StringIO()
    code = main([*COMMANDS["identify"], "--out", str(fifo)], out, err)
    assert code == 2 and "is not a regular file" in err.getvalue()
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    target, link = folder / "target.json", folder / "link.json"
    link.symlink_to(target)
    code = main([*COMMANDS["identify"], "--out", str(link)], out, err)
    assert code == 0
    assert link.is_symlink() and json.loads(target.read_text())["model"] == 36


def test_ctrl_c_is_one_line_and_exit_130() -> None:
    def interrupted(args: object, out: object, err: object) -> int:
        raise KeyboardInterrupt

    out, err = io.StringIO(), io.StringIO()
    code = run_cli(_build_parser, interrupted, ["identify", "--nominal", "n", "--measurements",
                                               "m", "--out", "o"], out, err)  # fmt: skip
    assert code == 130 and out.getvalue() == ""
    assert err.getvalue().startswith("interrupted: ") and err.getvalue().count("\n") == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--noise-pos", "10"], "--noise-pos: 10 is more than ten times the spread of the pos"),
        (["--noise-rot", "2"], "--noise-rot: 2 is more than 0.5 rad"),
        (["--noise-enc", "5"], "--noise-enc: 5 is more than ten times the spread of the rea"),
    ],
)
def test_a_sigma_in_the_wrong_unit_is_named(folder: Path, extra: list[str], message: str) -> None:
    out, err = io.StringIO(), io.StringIO()
    code = main([*COMMANDS["identify"], "--out", "r.json", *extra], out, err)
    assert code == 2 and out.getvalue() == "" and message in err.getvalue()
    sidecar = '{"noise": {"sigma_position": 5.0, "sigma_rotation": 1e-4}}'
    (folder / "m.meta.json").write_text(sidecar)  # 5 m: millimetres written as metres
    code = main([*COMMANDS["identify"], "--out", "r.json"], out, err)
    assert (
        code == 2
        and "m.meta.json: noise.sigma_position: 5 is more than ten times" in err.getvalue()
    )
    assert not (folder / "r.json").exists()


def test_estimate_with_a_sigma_names_the_option(folder: Path) -> None:
    out, err = io.StringIO(), io.StringIO()
    argv = [*COMMANDS["identify"], "--out", "r.json", "--noise", "estimate", "--noise-rot", "1e-4"]
    assert main(argv, out, err) == 2
    assert err.getvalue().endswith("do not also give --noise-rot\n")
