"""`python -m bench sweep` options: help with defaults, nonsense numbers refused up front."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import pytest

from bench.cli import build_parser, main


def _options(command: str) -> list[argparse.Action]:
    """The options of one `python -m bench` subcommand (without -h)."""
    parser = build_parser(io.StringIO(), io.StringIO())
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [a for a in sub.choices[command]._actions if a.option_strings and a.dest != "help"]


def test_every_option_has_help_and_shows_its_default() -> None:
    for action in _options("sweep"):
        assert action.help, action.option_strings
        if action.default is not None:
            assert "default" in action.help, action.option_strings
    out = io.StringIO()
    assert main(["sweep", "--help"], out, io.StringIO()) == 0
    text = " ".join(out.getvalue().split())
    for phrase in (
        "numbers of calibration poses, e.g. 30,60; each at least one pose more than the "
        "identification needs: 7, 8, 9 for models 36, 42, 48 (a point tracker: more, by the "
        "reflectors) (default 60)",
        "workspace half-range of the sampled poses' x, y, z around home [m] (default 0.05)",
        "around home [rad] (default 0.1)",
        "mujoco: every pose settled by the simulated servos",
        "analytic: encoder readings from the true inverse kinematics",
        "36: the joint centres a_i, b_i; 42: also the leg offsets L0_i; 48: also the leg "
        "scales s_i; PUS 54 or 60 (and drive scales), RSS 66 (default: 36, 54, 66)",
        "errors and bound are those of the gauge-fixed parameters (default base)",
        "(0.01 is 1 %, at most 0.1); needs --model 48 (default 0.0)",
        "local pool processes (default: all cores)",
        "fresh poses for the after-calibration pose error (default 20)",
    ):
        assert phrase in text, phrase


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--noise-enc=-1e-6"], "argument --noise-enc: must be a finite number >= 0, got -1e-6"),
        (["--joint-error", "nan"], "argument --joint-error: must be a finite number >= 0"),
        (["--offset-error", "inf"], "argument --offset-error: must be a finite number >= 0"),
        (["--translation", "-0.1"], "argument --translation: must be a finite number >= 0"),
        (["--rotation", "x"], "argument --rotation: expected a number, got 'x'"),
        (["--rot-per-pos", "0"], "argument --rot-per-pos: must be > 0, got 0"),
        (["--workers", "0"], "argument --workers: must be >= 1, got 0"),
        (["--chunk", "0"], "argument --chunk: must be >= 1, got 0"),
        (["--draws", "-2"], "argument --draws: must be >= 1, got -2"),
        (["--validation-poses", "0"], "argument --validation-poses: must be >= 1, got 0"),
        (["--seed", "-1"], "argument --seed: must be >= 0, got -1"),
        (["--poses", "30,0"], "argument --poses: must be >= 1, got 0"),
        (["--poses", "30,x"], "argument --poses: expected a whole number, got 'x'"),
        # Checked by SweepConfig: the same one-line error and exit code.
        (["--trials", "0"], "--trials: must be a whole number >= 1, got 0"),
        (["--poses", "6"], "--poses: each count must be >= 7 (one more than the identification"),
        (["--model", "48", "--poses", "8,30"], "--poses: each count must be >= 9 (one more"),
        (["--model", "47"], "argument --model: invalid choice: 47"),
        (["--frame", "world"], "argument --frame: invalid choice: 'world'"),
        (["--scale-error", "0.2"], "argument --scale-error: at most 0.1"),
        (
            ["--scale-error", "0.01"],
            "--scale-error: the 36-parameter model cannot absorb",
        ),
    ],
)
def test_nonsense_numbers_exit_2_with_one_line_and_no_output(
    tmp_path: Path, args: list[str], message: str
) -> None:
    out_dir = tmp_path / "sweep"
    argv = ["sweep", "--out", str(out_dir), "--noise-pos", "1e-6", "--executor", "serial", *args]
    err = io.StringIO()
    assert main(argv, io.StringIO(), err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not out_dir.exists()
