"""`bench run`'s output rule and the rules it shares with `bench sweep`.

Every case fails before any simulation: one `error:` line, exit 2, no file written.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from bench.cli import main
from bench.common.rules import minimum_poses
from bench.run.config import RunConfig
from bench.sweep.config import SweepConfig
from calib.errors import InputError
from calib.estimation.methods import REGISTRY


def _fails(argv: list[str]) -> str:
    """The one error line of a bench command that must fail (exit 2)."""
    err = io.StringIO()
    assert main(argv, io.StringIO(), err) == 2
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err.getvalue()
    return lines[0]


def test_an_unwritable_save_path_is_one_line_not_a_traceback() -> None:
    # /proc takes no new files, whatever the permission bits say to root.
    line = _fails(["run", "--save", "/proc/x.rrd", "--poses", "10"])
    assert line.startswith("error: --save /proc/x.rrd: cannot write")


def test_the_summary_may_not_overwrite_another_output(tmp_path: Path) -> None:
    save, summary = tmp_path / "run.rrd", tmp_path / "run.result.json"
    line = _fails(["run", "--save", str(save), "--summary", str(summary)])
    assert f"--summary {summary}: is also the --save (result) output" in line
    assert list(tmp_path.iterdir()) == []


def test_the_summary_in_a_missing_folder_is_refused_before_any_output(tmp_path: Path) -> None:
    summary = tmp_path / "missing" / "dir" / "s.json"
    line = _fails(["run", "--save", str(tmp_path / "run.rrd"), "--summary", str(summary)])
    assert f"--summary {summary}: folder {summary.parent} does not exist" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("save", "message"),
    [("", "--save: empty path; give a .rrd file name"), ("{tmp}/d.rrd", "is a directory")],
)
def test_bad_save_paths(tmp_path: Path, save: str, message: str) -> None:
    (tmp_path / "d.rrd").mkdir()
    line = _fails(["run", "--save", save.format(tmp=tmp_path)])
    assert message in line


def test_offset_and_scale_errors_the_model_cannot_absorb_are_refused_by_both_commands(
    tmp_path: Path,
) -> None:
    run = ["run", "--save", str(tmp_path / "r.rrd")]
    assert "--offset-error: the 36-parameter model" in _fails([*run, "--offset-error", "1e-3"])
    assert "--scale-error: the 42-parameter model" in _fails(
        [*run, "--model", "42", "--scale-error", "0.01"]
    )
    sweep = ["sweep", "--out", str(tmp_path / "s"), "--noise-pos", "1e-6"]
    assert "--offset-error: the 36-parameter model" in _fails([*sweep, "--offset-error", "1e-3"])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("model", "need"), [(36, 7), (42, 8), (48, 9)])
def test_one_minimum_pose_count_for_run_and_sweep(model: int, need: int) -> None:
    assert minimum_poses(model) == need  # type: ignore[arg-type]
    RunConfig(model=model, poses=need, recording=None)
    SweepConfig(sigma_positions=(1e-6,), model=model, poses=(need,))
    with pytest.raises(InputError, match=f"need at least {need} calibration poses"):
        RunConfig(model=model, poses=need - 1, recording=None)
    with pytest.raises(InputError, match=f"each count must be >= {need}"):
        SweepConfig(sigma_positions=(1e-6,), model=model, poses=(need - 1,))


def test_help_states_the_pose_rule() -> None:
    for command in ("run", "sweep"):
        out = io.StringIO()
        assert main([command, "--help"], out, io.StringIO()) == 0
        text = " ".join(out.getvalue().split())
        assert "one pose more than the identification needs: 7, 8, 9 for models 36, 42, 48" in text


def test_the_recording_folder_is_made_only_when_every_other_output_passes(
    tmp_path: Path,
) -> None:
    save = tmp_path / "new" / "run.rrd"
    bad = tmp_path / "missing" / "s.json"
    assert "--summary" in _fails(["run", "--save", str(save), "--summary", str(bad)])
    assert list(tmp_path.iterdir()) == []
    paths = RunConfig(recording=save).output_paths()
    assert paths is not None
    paths.check()
    assert list(tmp_path.iterdir()) == []  # checked, made only when the run writes
    assert paths.make_folder() == [save.parent]
    assert save.parent.is_dir() and list(save.parent.iterdir()) == []


def test_a_run_that_fails_leaves_no_folder_behind(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    # 10 mm of tracker noise: the identification refuses the data after the simulation.
    err = io.StringIO()
    argv = ["run", "--poses", "20", "--noise-pos", "1e-2", "--save", "deep/er/x.rrd"]
    assert main(argv, io.StringIO(), err) == 2
    errors = [line for line in err.getvalue().splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "not determined at this noise" in errors[0]
    assert errors[0].startswith("error: the simulated measurements (--noise-pos 0.01 m): ")
    assert list(tmp_path.iterdir()) == []


def test_one_method_registry_for_calib_run_and_sweep() -> None:
    out = io.StringIO()
    assert main(["run", "--help"], out, io.StringIO()) == 0
    text = " ".join(out.getvalue().split())
    for name, info in REGISTRY.items():
        assert f"{name}: {info.description}" in text
    assert set(SweepConfig(sigma_positions=(1e-6,)).estimators) <= set(REGISTRY)
    points = SweepConfig(sigma_positions=(1e-6,), tracker="points", poses=(20,))
    assert all(REGISTRY[name].points for name in points.estimators)
