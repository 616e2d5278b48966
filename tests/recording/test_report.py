"""`python -m bench report`: a calibration's recording from its files, read back as a person
meets it (bench.recording.readback: no view empty at the default cursor) and against the
figures `calib validate` prints: a real hexapod (examples/jugglebot, tracker frame, model
48, noise estimated), base-frame pose data with a blunder, point data in the tracker frame."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main as bench_main
from bench.recording.readback import default_cursor, layout_problems, read_layout, shown_entities
from bench.recording.tracker import TRACKER_FRAME
from bench.report.covariance import point_covariance, pose_covariance, std_mismatch
from bench.report.data import build_report
from calib.cli.main import main as calib_main
from calib.files.design_json import design_to_dict, write_design
from calib.mechanism.design import default_design
from calib.mechanism.frames import Frames, Transform
from calib.mechanism.ik import inverse_kinematics
from calib.mechanism.rotations import rotvec_to_matrix
from calib.observations.noise import PoseNoise
from calib.observations.points import PointMeasurements, write_point_csv
from calib.observations.poses import Measurements, write_csv
from tests.rrd_read import rrd_column
from tests.tracker_data import campaign, perturbed, poses, radius

DATA = Path(__file__).resolve().parents[2] / "examples" / "jugglebot"
TIMES = "\u00d7"


def _run(main: object, *argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(list(argv), out, err)  # type: ignore[operator]
    return code, out.getvalue(), err.getvalue()


def _identify(d: Path, nominal: Path, cal: Path, *extra: str) -> Path:
    result = d / "result.json"
    code, _, err = _run(calib_main, "identify", "--nominal", str(nominal), "--measurements",
                        str(cal), "--out", str(result), *extra)  # fmt: skip
    assert code == 0, err
    return result


def _report(nominal: Path, result: Path, cal: Path, held: list[Path], out: Path) -> str:
    code, stdout, err = _run(bench_main, "report", "--nominal", str(nominal), "--result",
                             str(result), "--measurements", str(cal),
                             *(["--held-out", *map(str, held)] if held else []),
                             "--save", str(out))  # fmt: skip
    assert code == 0, err
    return stdout


@pytest.fixture(scope="module")
def jugglebot(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("report_jugglebot")
    nominal, cal, held = DATA / "nominal.json", DATA / "calib.csv", DATA / "valid.csv"
    result = _identify(d, nominal, cal, "--model", "48", "--frame", "tracker", "--noise",
                       "estimate")  # fmt: skip
    code, _, err = _run(calib_main, "validate", "--geometry", str(result), "--measurements",
                        str(held), "--frame", "tracker", "--nominal", str(nominal), "--out",
                        str(d / "validation.json"))  # fmt: skip
    assert code == 0, err
    _report(nominal, result, cal, [held], d / "report.rrd")
    return {"dir": d, "result": result, "rrd": d / "report.rrd", "held": held, "cal": cal}


def test_the_real_machines_report_opens_with_nothing_empty(jugglebot: dict[str, Path]) -> None:
    path = jugglebot["rrd"]
    assert layout_problems(path) == []
    assert default_cursor(path, "pose") == 108 + 60 - 1
    views, timeline = read_layout(path)
    assert timeline == "pose"
    names = {v.name for v in views}
    assert {"leg residual before (nominal) [µm] vs displacement [mm]",
            "leg residual after [µm] vs displacement [mm]",
            "held-out residual RMS per leg [mm, log]", "calibration report [mm]",
            "parameter std [µm]"} <= names  # fmt: skip
    # A few mm in the identified base frame (known to the joints' std): written in mm.
    assert any(n.startswith("predicted position std [mm] over") for n in names)
    scene = next(v for v in views if v.name.startswith("calibration [m]"))
    (labels,) = rrd_column(path, "/world/base/joint_errors", "Arrows3D:labels")
    factor = float(labels[0].rsplit("x", 1)[1])
    assert f"arrows {TIMES}{factor:g} nominal→identified" in scene.name
    shown = shown_entities(path)[scene.name]
    # The identified tracker stands in the room, labelled; the legs are drawn at the cursor.
    assert f"/{TRACKER_FRAME}/identified" in shown and "/world/legs" in shown
    assert rrd_column(path, f"/{TRACKER_FRAME}/identified", "Points3D:show_labels") == [[True]]


def test_the_report_holds_the_figures_validate_prints(jugglebot: dict[str, Path]) -> None:
    validation = json.loads((jugglebot["dir"] / "validation.json").read_text())
    (text,) = rrd_column(jugglebot["rrd"], "/log/report", "TextDocument:text")
    for when in ("before", "after"):
        figure = f"{validation[when]['leg_rms_all_m'] * 1e3:10.4f}"
        assert f"leg residual RMS [mm] {when}" in text[0] and figure in text[0]
    assert "model adequacy: not tested (the noise was estimated" in text[0]
    assert "weighed by: noise from the result" in text[0]
    assert "held-out model adequacy: chi-square" in text[0]
    # Where each pose of the timeline comes from, by file line.
    assert f"108..167: {jugglebot['held']} (line = pose - 106)" in text[0]
    # Every parameter with its std, the leg scales in ppm.
    (params,) = rrd_column(jugglebot["rrd"], "/log/parameters", "TextDocument:text")
    assert params[0].count(" mm\n") + params[0].count(" mm```") >= 41
    assert params[0].count(" ppm") == 6


def test_the_accuracy_map_rests_on_the_results_own_covariance(
    jugglebot: dict[str, Path],
) -> None:
    data = build_report(str(DATA / "nominal.json"), str(jugglebot["result"]),
                        str(jugglebot["cal"]), [])  # fmt: skip
    m = data.calibration.measurements
    assert isinstance(m, Measurements)
    cov = pose_covariance(data.nominal, data.identified, data.frames, m, 48, data.result,
                          np.arange(len(m)))  # fmt: skip
    assert cov is not None
    mismatch = std_mismatch(cov, data.result)
    assert mismatch is not None and mismatch < 1e-6


def _blunder_campaign(d: Path) -> tuple[Path, Path, Path]:
    """Base-frame pose data of a model-42 machine, 10 um noise, a blunder at data row 20
    (line 22): 5 mm on leg 3's reading; and a held-out campaign."""
    rng = np.random.default_rng(5)
    nominal = default_design()
    truth = perturbed(nominal, 42, rng)
    noise = PoseNoise(10e-6, 50e-6, 1e-6)
    base = Frames(Transform.identity(), Transform.identity())
    cal = campaign(truth, base, *poses(nominal, 40, rng), noise, rng)
    q = cal.encoders.copy()
    q[20, 2] += 5e-3
    write_csv(Measurements(cal.positions, cal.quaternions, q, cal.metadata), d / "cal.csv")
    write_csv(campaign(truth, base, *poses(nominal, 15, rng), noise, rng), d / "held.csv")
    write_design(nominal, d / "nominal.json")
    return d / "nominal.json", d / "cal.csv", d / "held.csv"


def test_a_blunder_is_ringed_and_named_by_its_file_line(tmp_path: Path) -> None:
    nominal, cal, held = _blunder_campaign(tmp_path)
    result = _identify(tmp_path, nominal, cal, "--model", "42", "--method", "gls-robust")
    _report(nominal, result, cal, [held], tmp_path / "r.rrd")
    path = tmp_path / "r.rrd"
    assert layout_problems(path) == []
    text = rrd_column(path, "/charts/leg_residuals/text", "Points2D:labels")[0]
    assert "outliers: line 22 (rejected)" in text
    markers = rrd_column(path, "/charts/leg_residuals/markers", "Points2D:positions")[0]
    assert len(markers) == 40 * 6 + 6  # every leg of the blunder's pose ringed
    (report,) = rrd_column(path, "/log/report", "TextDocument:text")
    assert "outliers (ringed in the charts): line 22 (rejected)\n" in report[0]
    # Without the blunder the result predicts the held-out campaign.
    assert "held-out model adequacy: chi-square" in report[0] and "(passed" in report[0]


def test_a_report_without_held_out_poses_opens_with_nothing_empty(tmp_path: Path) -> None:
    nominal, cal, _ = _blunder_campaign(tmp_path)
    result = _identify(tmp_path, nominal, cal, "--method", "gls-robust")  # model 36
    _report(nominal, result, cal, [], tmp_path / "r.rrd")
    path = tmp_path / "r.rrd"
    assert layout_problems(path) == []
    assert default_cursor(path, "pose") == 40 - 1
    names = {v.name for v in read_layout(path)[0]}
    assert not any("held-out" in n for n in names)
    assert any(n.startswith("predicted position std [µm] over") for n in names)


def test_a_point_trackers_report_in_its_own_frame(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    nominal = default_design()
    truth = perturbed(nominal, 36, rng)
    c = rng.uniform(-0.8, 0.8, (2, 3)) * radius(nominal)
    c[:, 2] = np.abs(c[:, 2]) * 0.6
    tb = Transform(np.array([1.5, -0.4, 0.8]), rotvec_to_matrix([0.3, -0.2, 1.1]))
    sidecar = {"point_noise": {"sigma_point": 10e-6, "distance_coefficient": 0.0,
                               "sigma_encoder": 0.0}}  # fmt: skip
    for name, n in (("cal", 30), ("held", 12)):
        p, R = poses(nominal, n, rng)
        q = inverse_kinematics(truth, p, R)
        y = (np.einsum("nab,kb->nka", R, c) + p[:, None, :]) @ tb.rotation.T + tb.position
        y = y + rng.normal(0.0, 10e-6, y.shape)
        write_point_csv(PointMeasurements(y, q, sidecar), tmp_path / f"{name}.csv")
    doc = {**design_to_dict(nominal), "targets": (c + 2e-3).tolist()}
    (tmp_path / "n.json").write_text(json.dumps(doc))
    result = _identify(tmp_path, tmp_path / "n.json", tmp_path / "cal.csv", "--frame",
                       "tracker")  # fmt: skip
    out = _report(tmp_path / "n.json", result, tmp_path / "cal.csv", [tmp_path / "held.csv"],
                  tmp_path / "p.rrd")  # fmt: skip
    assert "12 held-out poses" in out
    path = tmp_path / "p.rrd"
    assert layout_problems(path) == []
    names = {v.name for v in read_layout(path)[0]}
    assert {"residual per coordinate after [µm] by pose",
            "held-out residual RMS per reflector [mm, log]"} <= names  # fmt: skip
    assert rrd_column(path, "/world/platform/targets/identified", "Points3D:positions")
    # The accuracy map's covariance is the identification's (the one core's, at the result).
    data = build_report(str(tmp_path / "n.json"), str(result), str(tmp_path / "cal.csv"), [])
    m = data.calibration.measurements
    assert isinstance(m, PointMeasurements) and data.base_in_tracker is not None
    cov = point_covariance(data.nominal, data.identified, data.targets["identified"],
                           data.base_in_tracker, m, 36, data.result, np.arange(len(m)))  # fmt: skip
    assert cov is not None
    mismatch = std_mismatch(cov, data.result)
    assert mismatch is not None and mismatch < 1e-6


def test_bad_input_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    nominal, cal, _ = _blunder_campaign(tmp_path)
    code, _, err = _run(bench_main, "report", "--nominal", str(nominal), "--result",
                        str(nominal), "--measurements", str(cal), "--save",
                        str(tmp_path / "r.rrd"))  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert err.startswith(f"error: {nominal}: not an identification result")
    assert not (tmp_path / "r.rrd").exists()
    code, _, err = _run(bench_main, "report", "--nominal", str(nominal), "--result",
                        str(nominal), "--measurements", str(cal), "--save", str(cal))  # fmt: skip
    assert code == 2 and "is an input of this command" in err


def test_the_real_machine_with_its_tracker_moved_gives_the_same_report(
    jugglebot: dict[str, Path], tmp_path: Path
) -> None:
    """Both sessions seen from trackers standing elsewhere (another place and turn for
    each day): the same figures, the frames found again without a guess."""
    from calib.mechanism.rotations import matrix_to_quat, quat_to_matrix
    from calib.observations.poses import read_csv

    moves = {"calib": (rotvec_to_matrix([0.4, -2.5, 1.0]), np.array([2.0, -1.5, 0.7])),
             "valid": (rotvec_to_matrix([0.0, 0.3, 2.0]), np.array([-1.0, 3.0, 0.2]))}  # fmt: skip
    for name, (R, p) in moves.items():
        m = read_csv(DATA / f"{name}.csv")
        turned = R @ quat_to_matrix(m.quaternions)
        moved = Measurements(m.positions @ R.T + p, matrix_to_quat(turned), m.encoders)
        write_csv(moved, tmp_path / f"{name}.csv")
    result = _identify(tmp_path, DATA / "nominal.json", tmp_path / "calib.csv", "--model", "48",
                       "--frame", "tracker", "--noise", "estimate")  # fmt: skip
    _report(DATA / "nominal.json", result, tmp_path / "calib.csv", [tmp_path / "valid.csv"],
            tmp_path / "moved.rrd")  # fmt: skip
    assert layout_problems(tmp_path / "moved.rrd") == []
    (moved_text,) = rrd_column(tmp_path / "moved.rrd", "/log/report", "TextDocument:text")
    (text,) = rrd_column(jugglebot["rrd"], "/log/report", "TextDocument:text")

    def tables(t: str) -> list[str]:
        return [line for line in t.splitlines() if "RMS [mm" in line]

    assert tables(moved_text[0]) == tables(text[0]) and len(tables(text[0])) == 8
