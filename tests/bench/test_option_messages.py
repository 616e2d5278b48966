"""Bench messages name the options the user typed, not the configuration's fields, and
implausible noise is refused up front."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import pytest

from bench.cli import main
from bench.common.rules import platform_radius
from bench.run.config import RunConfig
from bench.sweep.config import SweepConfig
from calib.errors import InputError
from calib.mechanism.design import default_design
from calib.planning.poses import PlanOptions

BOUND = "at most 0.015 m (5% of the platform radius 0.3 m); give metres"


def _error(argv: list[str]) -> str:
    out, err = io.StringIO(), io.StringIO()
    assert main(argv, out, err) == 2
    assert out.getvalue() == ""
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err.getvalue()
    return lines[0].removeprefix("error: ")


SWEEP_CASES = [
    (["--noise-pos", "1e-6", "--trials", "0"], "--trials: must be a whole number >= 1, got 0"),
    (
        ["--noise-pos", "1e-6", "--poses", "6,30"],
        "--poses: each count must be >= 7 (one more than the identification needs), got 6,30",
    ),
    (["--noise-pos", "1e-6,-1e-6"], "--noise-pos: need positive values, got 1e-06,-1e-06"),
    (
        ["--noise-pos", ","],
        "python -m bench sweep: argument --noise-pos: empty item in ',' (two commas in a row, "
        "or one at an end) (see --help)",
    ),
    (
        ["--noise-pos-range", "1e-6", "1e-5", "0"],
        "--noise-pos-range: COUNT must be a whole number >= 1, got 0",
    ),
    (
        ["--noise-pos-range", "0", "1e-5", "3"],
        "--noise-pos-range: FIRST and LAST must be positive finite numbers, got 0.0 1e-05",
    ),
    (["--noise-pos", "1e-6,10"], f"--noise-pos: 10 m is implausible noise; {BOUND}"),
    (
        ["--noise-pos-range", "1e-6", "0.1", "3"],
        f"--noise-pos: 0.1 m is implausible noise; {BOUND}",
    ),
    (
        ["--noise-pos", "1e-6", "--noise-enc", "0.5"],
        f"--noise-enc: 0.5 m is implausible noise; {BOUND}",
    ),
    (
        ["--noise-pos", "1e-2", "--rot-per-pos", "20"],
        "--rot-per-pos 20 times --noise-pos 0.01: 0.2 rad is implausible noise; at most "
        "0.1 rad (about 6 degrees); give radians",
    ),
    (
        ["--noise-pos", "1e-6", "--offset-error", "1e-3"],
        "--offset-error: the 36-parameter model cannot absorb leg-offset errors; use --model "
        "42 or 48",
    ),
    (
        ["--noise-pos", "1e-6", "--executor", "dask"],
        "--executor dask: needs the scheduler address; give it with --dask ADDRESS",
    ),
]


@pytest.mark.parametrize(("args", "message"), SWEEP_CASES)
def test_sweep_errors_name_the_option(tmp_path: Path, args: list[str], message: str) -> None:
    out = tmp_path / "s"
    assert _error(["sweep", "--out", str(out), *args, "--simulator", "analytic"]) == message
    assert not out.exists()


RUN_CASES = [
    (["--save", ""], "--save: empty path; give a .rrd file name"),
    (["--save", "  "], "--save: empty path; give a .rrd file name"),
    (["--summary", ""], "--summary: empty path; give a .json file name"),
    (["--save", "x.txt"], "--save: expected a .rrd file name, got 'x.txt'"),
    (["--noise-pos", "10"], f"--noise-pos: 10 m is implausible noise; {BOUND}"),
    (
        ["--noise-rot", "1"],
        "--noise-rot: 1 rad is implausible noise; at most 0.1 rad (about 6 degrees); give radians",
    ),
    (
        ["--poses", "5"],
        "--poses: need at least 7 calibration poses for model 36 (one more "
        "than the identification needs), got 5",
    ),
]


@pytest.mark.parametrize(("args", "message"), RUN_CASES)
def test_run_errors_name_the_option(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], message: str
) -> None:
    monkeypatch.chdir(tmp_path)
    assert _error(["run", *args]) == message
    assert list(tmp_path.iterdir()) == []


def test_the_noise_bound_follows_the_design_and_lets_a_poor_tracker_through() -> None:
    assert platform_radius(default_design()) == pytest.approx(0.3)
    RunConfig(noise_pos=1e-2, recording=None)  # 10 mm: poor, but a tracker's noise
    SweepConfig(sigma_positions=(1e-2,))
    with pytest.raises(InputError, match=r"^--noise-pos: 0\.02 m is implausible"):
        RunConfig(noise_pos=2e-2, recording=None)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: RunConfig(tracker="laser"), "--tracker: expected 'pose' or 'points', got 'laser'"),
        (
            lambda: SweepConfig((1e-6,), tracker="laser"),
            "--tracker: expected 'pose' or 'points', got 'laser'",
        ),
        (lambda: PlanOptions(tracker="laser"), "tracker: expected 'pose' or 'points', got 'laser'"),
    ],
)
def test_a_tracker_kind_outside_the_shared_ones_is_refused(
    make: Callable[[], object], message: str
) -> None:
    with pytest.raises(InputError) as info:
        make()
    assert str(info.value) == message
