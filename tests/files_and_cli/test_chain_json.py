"""Geometry JSON of every architecture: round trips, UPS unchanged, one-line field errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calib.errors import InputError
from calib.files.chain_json import (
    chain_design_from_dict,
    chain_design_to_dict,
    read_chain_design,
    write_chain_design,
)
from calib.files.design_json import read_design, write_design
from calib.mechanism.chains.kinds import chains_of
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.design import default_design
from tests.chain_sets import nominal_sets, perturbed

SETS = nominal_sets()


@pytest.mark.parametrize("name", sorted(SETS))
def test_round_trip_is_exact(name: str, tmp_path: Path) -> None:
    chains = perturbed(SETS[name], 8)
    design = chains.design
    path = tmp_path / "g.json"
    write_chain_design(design, path)
    back = chains_of(read_chain_design(path), chains.model)
    np.testing.assert_array_equal(back.to_theta(), chains.to_theta())
    assert back.stroke == chains.stroke
    # A second write gives the same bytes: nothing was lost or reordered.
    write_chain_design(back.design, tmp_path / "h.json")
    assert (tmp_path / "h.json").read_bytes() == path.read_bytes()


def test_ups_files_are_unchanged(tmp_path: Path) -> None:
    design = default_design()
    write_design(design, tmp_path / "old.json")
    write_chain_design(design, tmp_path / "new.json")
    assert (tmp_path / "new.json").read_bytes() == (tmp_path / "old.json").read_bytes()
    assert "architecture" not in json.loads((tmp_path / "new.json").read_text())
    data = json.loads((tmp_path / "old.json").read_text())
    data["architecture"] = "UPS"
    back = chain_design_from_dict(data, "u.json")
    assert isinstance(back, type(design))
    assert back.allclose(design)


def test_ups_reader_refuses_other_architectures(tmp_path: Path) -> None:
    write_chain_design(rss_design(), tmp_path / "rss.json")
    with pytest.raises(InputError, match=r"rss\.json: field architecture: 'RSS' geometry"):
        read_design(tmp_path / "rss.json")


def _pus() -> dict[str, Any]:
    return chain_design_to_dict(default_pus_design())


def _rss() -> dict[str, Any]:
    return chain_design_to_dict(rss_design())


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({**_pus(), "architecture": "PUU"}, "g.json: field architecture: expected one of"),
        ({k: v for k, v in _pus().items() if k != "rod_lengths"},
         "g.json: missing field rod_lengths (architecture PUS)"),
        ({**_pus(), "rail_direction": [0, 0, 1]}, "g.json: unknown field(s) rail_direction"),
        ({**_pus(), "rail_origins": [[0, 0, 0]] * 5}, "g.json: field rail_origins: expected 6"),
        ({**_pus(), "rod_lengths": [0.5] * 5 + ["x"]},
         "g.json: field rod_lengths[5]: expected a number"),
        ({**_pus(), "rail_directions": [[0, 0, 2]] * 6},
         "g.json: rail_directions: leg 1 has length 2, not a unit vector"),
        ({**_pus(), "scales": [1, 1, 1, 1, 1, -1]}, "g.json: scales: leg 6 has scale -1.0"),
        ({**_pus(), "stroke": [0.2, 0.1]}, "g.json: stroke: q_min 0.2 must be below"),
        ({**_rss(), "crank_offsets": [0.0] * 7}, "g.json: field crank_offsets: expected 6"),
        ({**_rss(), "crank_lengths": [0.1] * 5 + [0.0]},
         "g.json: crank_lengths: leg 6 has non-positive length"),
        ({**_rss(), "scales": [1.0] * 6}, "g.json: unknown field(s) scales"),
        ({**_rss(), "targets": []}, "g.json: field targets: expected a non-empty list"),
    ],
)  # fmt: skip
def test_bad_fields_are_one_line_errors(data: dict[str, Any], message: str) -> None:
    with pytest.raises(InputError) as info:
        chain_design_from_dict(data, "g.json")
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text
