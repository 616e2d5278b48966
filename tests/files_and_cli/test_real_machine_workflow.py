"""The real-machine workflow on the command line: identify in the tracker's frame, register
a later campaign, validate on held-out poses; and the guards that real data needs."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from calib.cli.main import main
from calib.estimation.gauge import frames_in_gauge, to_gauge
from calib.files.design_json import read_design, read_frames, write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform, platform_in_tracker
from calib.mechanism.rotations import matrix_to_quat, rotvec_to_matrix
from calib.observations.poses import Measurements, write_csv
from tests.tracker_data import campaign, perturbed, poses, random_frames


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def machine(tmp_path: Path) -> dict[str, object]:
    """A hidden machine with scale errors, two noise-free campaigns with the tracker moved."""
    rng = np.random.default_rng(41)
    nominal = default_design()
    truth = perturbed(nominal, 48, rng)
    first, second = random_frames(nominal, rng), random_frames(nominal, rng, upside_down=True)
    write_design(nominal, tmp_path / "nominal.json")
    write_csv(campaign(truth, first, *poses(nominal, 50, rng)), tmp_path / "cal.csv")
    write_csv(campaign(truth, second, *poses(nominal, 30, rng)), tmp_path / "held.csv")
    return {"dir": tmp_path, "nominal": nominal, "truth": truth, "second": second}


def test_identify_register_validate(machine: dict[str, object]) -> None:
    d = machine["dir"]
    assert isinstance(d, Path)
    code, out, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "r.json"), "--model", "48", "--frame", "tracker",
    )  # fmt: skip
    assert (code, err) == (0, "")
    assert "model adequacy" in out
    result = json.loads((d / "r.json").read_text())
    assert result["model"] == 48 and len(result["parameter_std"]) == 48
    assert result["frame"] == "tracker" and len(result["leg_scales"]) == 6
    assert set(result["base_in_tracker"]) == {"position", "quaternion"}
    assert result["adequacy"]["passed"] is True
    code, out, err = run(
        "register", "--geometry", str(d / "r.json"), "--measurements", str(d / "held.csv"),
        "--out", str(d / "r2.json"),
    )  # fmt: skip
    assert (code, err) == (0, "")
    truth, nominal, second = machine["truth"], machine["nominal"], machine["second"]
    _, G, H = to_gauge(truth, nominal)  # type: ignore[arg-type]
    expected = frames_in_gauge(second, G, H)  # type: ignore[arg-type]
    got = read_frames(d / "r2.json")
    assert got is not None
    for name in ("base_in_tracker", "marker_in_platform"):
        a, b = getattr(got, name), getattr(expected, name)
        # Noise-free: the registration solves exactly (round-off of the 1e-12 geometry).
        assert np.abs(a.position - b.position).max() <= 1e-9
        assert np.abs(a.rotation - b.rotation).max() <= 1e-9
    # The re-registered result is still a geometry the next command reads.
    assert read_design(d / "r2.json").allclose(read_design(d / "r.json"))
    code, out, err = run(
        "validate", "--geometry", str(d / "r.json"), "--measurements", str(d / "held.csv"),
        "--frame", "tracker", "--nominal", str(d / "nominal.json"), "--out", str(d / "v.json"),
    )  # fmt: skip
    assert (code, err) == (0, "")
    assert "before" in out and "after" in out
    report = json.loads((d / "v.json").read_text())
    assert report["after"]["leg_rms_all_m"] <= 1e-11
    assert report["before"]["leg_rms_all_m"] > 1e-5


def test_an_output_that_is_an_input_is_refused(machine: dict[str, object]) -> None:
    d = machine["dir"]
    assert isinstance(d, Path)
    before = (d / "cal.csv").read_bytes()
    code, _, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "cal.csv"),
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "is an input" in err
    assert (d / "cal.csv").read_bytes() == before


def test_tracker_frame_data_in_base_mode_is_refused_with_a_hint(
    machine: dict[str, object],
) -> None:
    d = machine["dir"]
    assert isinstance(d, Path)
    code, _, err = run(
        "identify", "--nominal", str(d / "nominal.json"), "--measurements", str(d / "cal.csv"),
        "--out", str(d / "r.json"),
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "--frame tracker" in err
    assert not (d / "r.json").exists()


def _base_files(tmp_path: Path, seed: int = 7) -> tuple[Path, Path, Measurements]:
    rng = np.random.default_rng(seed)
    nominal = default_design()
    m = campaign(perturbed(nominal, 36, rng), Frames.identity(), *poses(nominal, 40, rng))
    write_design(nominal, tmp_path / "nominal.json")
    return tmp_path / "nominal.json", tmp_path / "m.csv", m


def test_xyzw_quaternions_are_named(tmp_path: Path) -> None:
    nominal, csv, m = _base_files(tmp_path)
    xyzw = Measurements(m.positions, m.quaternions[:, [1, 2, 3, 0]], m.encoders)
    write_csv(xyzw, csv)
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(csv),
        "--out", str(tmp_path / "r.json"), "--frame", "tracker",
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "look like x,y,z,w order" in err
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("frame", ["base", "tracker"])
def test_swapped_encoder_columns_warn_naming_the_legs(tmp_path: Path, frame: str) -> None:
    nominal, csv, m = _base_files(tmp_path, 8)
    q = m.encoders[:, [1, 0, 2, 3, 4, 5]]  # legs 1 and 2 (one base pair) swapped
    frames = Frames.identity()
    if frame == "tracker":
        frames = Frames(
            Transform(np.array([1.0, 2.0, 0.5]), rotvec_to_matrix([0.2, -0.4, 2.0])),
            Transform(np.array([0.02, 0.0, 0.05]), rotvec_to_matrix([0.0, 0.3, 0.0])),
        )
    p_t, R_t = platform_in_tracker(frames, m.positions, m.rotations)
    write_csv(Measurements(p_t, matrix_to_quat(R_t), q), csv)
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(csv),
        "--out", str(tmp_path / "r.json"), "--frame", frame,
    )  # fmt: skip
    if frame == "tracker":
        # The frames cannot be registered to legs that are not the poses' legs: the
        # relative rotations misfit, and the message says what to look for.
        assert code == 2 and err.count("\n") == 1
        assert "swapped or mislabelled encoder columns" in err
        assert not (tmp_path / "r.json").exists()
        return
    assert code == 0, err
    # One line names the permutation; the legs it names get no far-joint line of their own.
    lines = [line for line in err.splitlines() if "permuted" in line or "from nominal" in line]
    assert len(lines) == 1, err
    assert "q1 behaves as leg 2's, q2 behaves as leg 1's" in lines[0]


def test_legs_swapped_across_base_pairs_are_relabelled_and_named(tmp_path: Path) -> None:
    nominal, csv, m = _base_files(tmp_path, 8)
    # Legs 2 and 3 sit in different base pairs, 0.45 m apart. With the offsets free the
    # swap is an exact fit with the two legs' joints exchanged, so the fit says nothing
    # is wrong: only the joints' distance from the nominal shows it.
    q = m.encoders[:, [0, 2, 1, 3, 4, 5]]
    write_csv(Measurements(m.positions, m.quaternions, q), csv)
    code, _, err = run(
        "identify", "--nominal", str(nominal), "--measurements", str(csv),
        "--out", str(tmp_path / "r.json"), "--model", "42",
    )  # fmt: skip
    assert code == 0
    lines = [line for line in err.splitlines() if "permuted" in line or "from nominal" in line]
    assert len(lines) == 1, err
    assert "q2 behaves as leg 3's, q3 behaves as leg 2's" in lines[0]
