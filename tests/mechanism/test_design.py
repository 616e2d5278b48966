"""Design validation, parameter vectors, and the geometry JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.errors import DesignError, InputError
from calib.files.design_json import design_to_dict, read_design, write_design
from calib.mechanism.design import (
    Design,
    chain_indices,
    default_design,
    hexapod_design,
    parameter_names,
)


def test_theta_order_is_the_papers() -> None:
    d = default_design()
    theta = d.to_theta(42)
    names = parameter_names(42)
    assert names[:7] == ("a1x", "a1y", "a1z", "b1x", "b1y", "b1z", "a2x")
    assert names[36:] == tuple(f"L0_{i}" for i in range(1, 7))
    np.testing.assert_array_equal(theta[6 * 2 : 6 * 2 + 3], d.platform_joints[2])
    np.testing.assert_array_equal(theta[6 * 2 + 3 : 6 * 3], d.base_joints[2])
    np.testing.assert_array_equal(theta[36:], d.leg_offsets)
    np.testing.assert_array_equal(chain_indices(2, 42), [12, 13, 14, 15, 16, 17, 38])
    assert d.with_theta(theta).allclose(d)
    np.testing.assert_array_equal(d.with_theta(theta[:36]).leg_offsets, d.leg_offsets)


def test_arrays_are_read_only_copies() -> None:
    b = default_design().base_joints.copy()
    d = Design(b, default_design().platform_joints, default_design().leg_offsets)
    b[0, 0] = 99.0
    assert d.base_joints[0, 0] != 99.0
    with pytest.raises(ValueError, match="read-only"):
        d.base_joints[0, 0] = 1.0


def _fields(**over: Any) -> dict[str, Any]:
    d = default_design()
    out: dict[str, Any] = {
        "base_joints": d.base_joints.copy(),
        "platform_joints": d.platform_joints.copy(),
        "leg_offsets": d.leg_offsets.copy(),
        "stroke": d.stroke,
    }
    out.update(over)
    return out


def _coincident() -> np.ndarray:
    b = default_design().base_joints.copy()
    b[4] = b[1]
    return b


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"base_joints": np.zeros((5, 3))}, r"base_joints: expected shape \(6, 3\)"),
        ({"platform_joints": [[0, 0, "x"]] * 6}, "platform_joints: not an array of numbers"),
        (
            {"leg_offsets": [1, 1, 1, np.nan, 1, 1]},
            r"leg_offsets: non-finite value at index \(3,\)",
        ),
        ({"leg_offsets": [1, 1, 1, 1, 0.0, 1]}, "leg_offsets: leg 5 has non-positive offset"),
        ({"base_joints": _coincident()}, "base_joints: joints of legs 2 and 5 coincide"),
        ({"stroke": (0.2, 0.1)}, "stroke: q_min 0.2 must be below q_max 0.1"),
        ({"stroke": (-5.0, 0.1)}, "stroke: q_min would make a leg length zero"),
        ({"stroke": (0.0, np.inf)}, "stroke: non-finite value"),
    ],
)
def test_design_validation_names_the_field(over: dict[str, Any], message: str) -> None:
    with pytest.raises(DesignError, match=message):
        Design(**_fields(**over))


def test_hexapod_design_rejects_non_positive_sizes() -> None:
    with pytest.raises(DesignError, match="home_height: must be a positive number"):
        hexapod_design(home_height=-1.0)
    with pytest.raises(DesignError, match="base_radius"):
        hexapod_design(base_radius=float("nan"))


def test_model_and_theta_shape_are_checked() -> None:
    with pytest.raises(DesignError, match="model: expected 36, 42 or 48, got 40"):
        default_design().to_theta(40)  # type: ignore[arg-type]
    with pytest.raises(DesignError, match=r"theta: expected shape \(36,\), \(42,\) or \(48,\)"):
        default_design().with_theta(np.zeros(12))


@pytest.mark.parametrize("stroke", [(0.0, 0.2), None])
def test_json_round_trip_is_bit_identical(
    tmp_path: Path, stroke: tuple[float, float] | None
) -> None:
    rng = np.random.default_rng(60)
    d = default_design()
    d = d.with_theta(d.to_theta(42) + rng.normal(0, 1e-3, 42)).with_stroke(stroke)
    path = tmp_path / "g.json"
    write_design(d, path)
    back = read_design(path)
    np.testing.assert_array_equal(back.to_theta(42), d.to_theta(42))
    assert back.stroke == d.stroke
    assert ("stroke" in json.loads(path.read_text())) == (stroke is not None)
    assert "leg_scales" not in json.loads(path.read_text())  # all 1: the field is optional
    assert [p.name for p in tmp_path.iterdir()] == ["g.json"]  # no temporary left behind
    scaled = d.with_theta(np.concatenate([d.to_theta(42), 1.0 + rng.normal(0, 1e-2, 6)]))
    write_design(scaled, path)
    np.testing.assert_array_equal(read_design(path).to_theta(48), scaled.to_theta(48))


def test_leg_scales_outside_a_plausible_range_are_refused() -> None:
    d = default_design()
    with pytest.raises(DesignError, match=r"leg_scales: leg 2 has scale 0\.001"):
        d.with_theta(np.concatenate([d.to_theta(42), [1.0, 1e-3, 1.0, 1.0, 1.0, 1.0]]))


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "nominal.json"
    path.write_text(text)
    return path


def _json(**over: Any) -> str:
    data = design_to_dict(default_design())
    data.update(over)
    return json.dumps({k: v for k, v in data.items() if v is not None})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty file"),
        ("{", "invalid JSON"),
        ("[1, 2]", "expected a JSON object"),
        (_json(leg_offsets=None), "missing field leg_offsets"),
        (_json(base_joints=[[0, 0, 0]] * 5), "field base_joints: expected 6 joints, got 5"),
        (_json(platform_joints=[[0, 0]] * 6), r"field platform_joints\[0\]: expected 3 entries"),
        (_json(leg_offsets=[1, 1, "a", 1, 1, 1]), r"field leg_offsets\[2\]: expected a number"),
        (_json(leg_offsets=[1, 1, True, 1, 1, 1]), r"field leg_offsets\[2\]: expected a number"),
        ('{"base_joints": NaN}', "non-finite number NaN"),
        (_json(stroke=[0.1]), "field stroke: expected 2 entries"),
        (_json(leg_offsets=[1, 1, 1, 1, 1, -1]), "leg 6 has non-positive offset"),
    ],
)
def test_bad_geometry_json_names_file_and_field(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError, match=message) as info:
        read_design(path)
    assert str(info.value).startswith(str(path))
    assert "\n" not in str(info.value)


def test_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot read"):
        read_design(tmp_path / "absent.json")
