"""calib as a library: the API writes the command line's files to the last byte.

The data come from the bench (`bench run`, tracker frame, leg-scale errors, noise): one
campaign per tracker kind, split by rows into a calibration, a held-out and a later set.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import calib
from bench.run.config import RunConfig
from bench.run.experiment import run_experiment
from calib.cli.main import main
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.warning_records import WarningCode

ROOT = Path(__file__).resolve().parents[2]
# Rows of each bench campaign: calibration, held-out, later.
SPLIT = (30, 10, 10)


def split_campaign(csv: Path, folder: Path) -> None:
    """cal.csv, held.csv and later.csv from the rows of `csv`, each with its sidecar."""
    lines = csv.read_text().splitlines(keepends=True)
    header, rows = lines[0], lines[1:]
    assert len(rows) == sum(SPLIT)
    start = 0
    for name, size in zip(("cal", "held", "later"), SPLIT, strict=True):
        (folder / f"{name}.csv").write_text(header + "".join(rows[start : start + size]))
        shutil.copy(csv.with_name(csv.stem + ".meta.json"), folder / f"{name}.meta.json")
        start += size


@pytest.fixture(scope="module", params=["pose", "points"])
def bench(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with nominal.json, cal.csv, held.csv, later.csv of one bench campaign."""
    folder = tmp_path_factory.mktemp(f"bench_{request.param}")
    run_experiment(
        RunConfig(
            seed=7, poses=sum(SPLIT), validation=5, model=48, frame="tracker",
            scale_sigma=0.01, tracker=request.param, targets=3 if request.param == "points" else 1,
            recording=folder / "run.rrd",
        )
    )  # fmt: skip
    shutil.copy(folder / "run.nominal.json", folder / "nominal.json")
    split_campaign(folder / "run.csv", folder)
    return folder


def cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


def identify_both(d: Path, model: int) -> tuple[calib.Result, tuple[str, str]]:
    """The API's result (written to api.json) and the CLI's stdout and stderr (cli.json)."""
    code, out, err = cli(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "cli.json"), "--model", str(model), "--frame", "tracker",
    )  # fmt: skip
    assert code == 0, err
    nominal = calib.read_design(d / "nominal.json")
    result = calib.identify(nominal, calib.read_measurements(d / "cal.csv"), model, "tracker")
    result.to_json(d / "api.json")
    return result, (out, err)


def test_identify_writes_the_command_lines_file_byte_for_byte(bench: Path) -> None:
    result, (out, err) = identify_both(bench, 48)
    assert (bench / "api.json").read_bytes() == (bench / "cli.json").read_bytes()
    assert out == f"{result.summary}\nwrote {bench / 'cli.json'}\n"
    assert result.identification is not None and result.content["model"] == 48
    assert result.content["frame"] == "tracker" and result.content["adequacy"]["passed"]
    assert err == "" and result.warnings == ()


def test_warnings_are_records_the_file_and_stderr_carry(bench: Path) -> None:
    """Model 36 on legs with 1 % scale errors: the data do not fit, and both say so."""
    result, (_, err) = identify_both(bench, 36)
    assert (bench / "api.json").read_bytes() == (bench / "cli.json").read_bytes()
    codes = {w.code for w in result.warnings}
    assert WarningCode.INADEQUATE in codes, result.warnings
    assert json.loads((bench / "cli.json").read_text())["warnings"] == [
        w.message for w in result.warnings
    ]
    assert err == "".join(w.line() + "\n" for w in result.warnings)


def test_validate_and_register_equal_the_command_line(bench: Path) -> None:
    d = bench
    identify_both(d, 48)
    nominal = calib.read_design(d / "nominal.json")
    result = calib.identify(nominal, calib.read_measurements(d / "cal.csv"), 48, "tracker")
    code, out, err = cli(
        "validate", "--geometry", str(d / "cli.json"), "--measurements", str(d / "held.csv"),
        "--frame", "tracker", "--nominal", str(d / "nominal.json"), "--out", str(d / "v.json"),
    )  # fmt: skip
    assert code == 0, err
    held = calib.read_measurements(d / "held.csv")
    report = calib.validate(result, held, nominal=nominal, frame="tracker")
    report.to_json(d / "v_api.json")
    assert (d / "v_api.json").read_bytes() == (d / "v.json").read_bytes()
    assert out == f"{report.summary}\nwrote {d / 'v.json'}\n"
    assert err == "".join(w.line() + "\n" for w in report.warnings)
    assert report.content["warnings"] == [w.message for w in report.warnings]
    assert set(report.content) >= {"before", "after", "adequacy", "geometry_allowance"}
    code, out, err = cli(
        "register", "--geometry", str(d / "cli.json"), "--measurements", str(d / "later.csv"),
        "--out", str(d / "r2.json"),
    )  # fmt: skip
    assert code == 0, err
    later = calib.read_measurements(d / "later.csv")
    again = calib.register(result, later)
    again.to_json(d / "r2_api.json")
    assert (d / "r2_api.json").read_bytes() == (d / "r2.json").read_bytes()
    assert out == f"{again.summary}\nwrote {d / 'r2.json'}\n".replace(
        "the identification result", str(d / "cli.json")
    )
    assert err == "".join(w.line() + "\n" for w in again.warnings)
    assert again.content["registration"]["warnings"] == [w.message for w in again.warnings]
    # A result read back from its file is the same result to register with.
    assert calib.register(calib.read_result(d / "cli.json"), later).content == again.content


def test_plan_writes_the_command_lines_files(tmp_path: Path) -> None:
    write_design(default_design(), tmp_path / "n.json")
    code, _, err = cli(
        "plan", "--nominal", str(tmp_path / "n.json"), "--poses", "12,14", "--out",
        str(tmp_path / "cli.csv"), "--candidates", "400", "--random-sets", "20",
    )  # fmt: skip
    assert code == 0, err
    plan = calib.plan(calib.read_design(tmp_path / "n.json"), poses=(12, 14), candidates=400,
                      random_sets=20)  # fmt: skip
    written = plan.to_csv(tmp_path / "api.csv")
    assert [p.name for p in written] == [
        "api.K12.csv", "api.K12.meta.json", "api.K14.csv", "api.K14.meta.json",
    ]  # fmt: skip
    for k in (12, 14):
        for suffix in (".csv", ".meta.json"):
            ours, theirs = tmp_path / f"api.K{k}{suffix}", tmp_path / f"cli.K{k}{suffix}"
            assert ours.read_bytes() == theirs.read_bytes()


def test_choices_are_checked_at_the_boundary(bench: Path) -> None:
    nominal = calib.read_design(bench / "nominal.json")
    data = calib.read_measurements(bench / "cal.csv")
    for kwargs, text in (
        ({"frame": "trackers"}, "frame: expected one of 'base', 'tracker', got 'trackers'"),
        ({"method": "ols"}, "method: expected one of 'gls', 'gls-robust', 'paper', got 'ols'"),
        ({"model": 37}, "model: expected 36, 42, 48 (UPS), 54, 60 (PUS) or 66 (RSS), got 37"),
        ({"noise": "guess"}, "noise: expected calib.Noise(...), None or 'estimate', got 'guess'"),
    ):
        with pytest.raises(calib.InputError) as caught:
            calib.identify(nominal, data, **kwargs)
        assert str(caught.value) == text
    with pytest.raises(calib.InputError, match="noise encoder: must be a finite number >= 0"):
        calib.Noise(encoder=-1.0)
    assert calib.Frame("tracker") is calib.Frame.TRACKER and calib.ParameterModel(48).names[-1] == (
        "s_6"
    )


def test_the_public_names_resolve_and_import_calib_stays_light() -> None:
    assert set(calib.__all__) <= set(dir(calib))
    for name in calib.__all__:
        assert getattr(calib, name) is not None, name
    # Importing every estimator module leaves the API's names the functions.
    import calib.estimation.paper as _  # noqa: F401

    assert callable(calib.identify) and calib.identify.__module__ == "calib.api"
    code = (
        "import sys, calib, calib.mechanism.fk; "
        "heavy = [m for m in ('calib.api', 'calib.estimation.procedure', 'numba', "
        "'scipy.optimize') "
        "if m in sys.modules]; print(heavy)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def readme_example() -> str:
    """The Python block of the README's section "calib as a library"."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## calib as a library\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.mark.parametrize("bench", ["pose"], indirect=True)
def test_the_readme_example_runs_and_writes_the_command_lines_files(
    bench: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(bench)
    exec(compile(readme_example(), "README.md", "exec"), {})
    printed = capsys.readouterr().out
    assert "identified 48 parameters (gls) from 30 poses" in printed
    assert "held-out validation on 10 poses of held.csv" in printed
    noise = ("--noise-pos", "1e-5", "--noise-rot", "5e-5", "--noise-enc", "0")
    commands = (
        ("identify", "--nominal", "nominal.json", "--measurements", "cal.csv", "--out",
         "c_result.json", "--model", "48", "--frame", "tracker", "--method", "gls", *noise),
        ("validate", "--geometry", "c_result.json", "--measurements", "held.csv",
         "--nominal", "nominal.json", "--frame", "tracker", "--out", "c_validation.json"),
        ("register", "--geometry", "c_result.json", "--measurements", "later.csv", "--out",
         "c_result2.json"),
        ("plan", "--nominal", "nominal.json", "--poses", "30", "--out", "c_plan.csv"),
    )  # fmt: skip
    for argv in commands:
        code, _, err = cli(*argv)
        assert code == 0, err
    for name in ("result.json", "validation.json", "result2.json", "plan.csv", "plan.meta.json"):
        assert (bench / name).read_bytes() == (bench / f"c_{name}").read_bytes(), name


@pytest.mark.parametrize("bench", ["pose"], indirect=True)
def test_designs_and_measurements_built_in_memory_are_taken_as_they_are(bench: Path) -> None:
    nominal = calib.read_design(bench / "nominal.json")
    data = calib.read_measurements(bench / "cal.csv")
    from_files = calib.identify(nominal, data, 48, "tracker")
    in_memory = calib.identify(nominal.geometry, data.values, 48, "tracker")
    assert in_memory.content == from_files.content
    with pytest.raises(calib.InputError, match=r"design: expected calib\.Design"):
        calib.identify("nominal.json", data)  # type: ignore[arg-type]
