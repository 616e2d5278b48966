"""One output rule for calib's command line: bad outputs are one line, before any work."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.files.design_json import write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames
from calib.observations.poses import read_csv, to_csv_text
from tests.tracker_data import campaign, perturbed, poses


@pytest.fixture
def inputs(tmp_path: Path) -> tuple[Path, Path]:
    rng = np.random.default_rng(3)
    nominal = default_design()
    m = campaign(perturbed(nominal, 36, rng), Frames.identity(), *poses(nominal, 30, rng))
    write_design(nominal, tmp_path / "n.json")
    (tmp_path / "m.csv").write_text(to_csv_text(m))
    return tmp_path / "n.json", tmp_path / "m.csv"


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    return main(list(argv), out, err), out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    ("out", "message"),
    [(".", "is a directory"), ("", "empty path"), ("missing/r.json", "does not exist")],
)
def test_bad_out_is_one_line_and_nothing_is_written(
    inputs: tuple[Path, Path], out: str, message: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    nominal, meas = inputs
    monkeypatch.chdir(meas.parent)
    before = sorted(p.name for p in meas.parent.iterdir())
    code, stdout, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(meas), "--out", out
    )
    assert code == 2 and stdout == "" and err.count("\n") == 1 and message in err
    assert sorted(p.name for p in meas.parent.iterdir()) == before


@pytest.mark.parametrize("which", ["nominal", "measurements", "sidecar"])
def test_an_input_as_out_is_refused(inputs: tuple[Path, Path], which: str) -> None:
    nominal, meas = inputs
    target = {"nominal": nominal, "measurements": meas, "sidecar": meas.with_suffix(".meta.json")}[
        which
    ]
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(meas), "--out", str(target)
    )
    # A sidecar's name is refused as such, before asking whether it is an input.
    expected = "named like the metadata sidecar" if which == "sidecar" else "is an input"
    assert code == 2 and expected in err


def test_a_byte_order_mark_is_accepted(inputs: tuple[Path, Path]) -> None:
    _, meas = inputs
    plain = read_csv(meas)
    meas.write_bytes(b"\xef\xbb\xbf" + meas.read_bytes())
    np.testing.assert_array_equal(read_csv(meas).encoders, plain.encoders)


def test_a_malformed_sidecar_only_blocks_when_the_noise_comes_from_it(
    inputs: tuple[Path, Path],
) -> None:
    nominal, meas = inputs
    meas.with_suffix(".meta.json").write_text("{not json")
    out = str(meas.parent / "r.json")
    base = ["identify", "--nominal", str(nominal), "--measurements", str(meas), "--out", out]
    code, _, err = run(*base)
    assert code == 2 and "invalid JSON" in err and not Path(out).exists()
    code, _, err = run(*base, "--noise-pos", "1e-5", "--noise-rot", "5e-5", "--noise-enc", "0")
    assert code == 0 and err.startswith("warning: ignored") and Path(out).exists()
