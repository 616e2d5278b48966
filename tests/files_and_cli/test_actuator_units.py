"""The noise sentences give an RSS motor's encoder sigma in urad (its readings are rad),
a PUS carriage's and a UPS leg's in um: identify's weighting line and validate's note."""

from __future__ import annotations

import numpy as np
import pytest

import calib
from calib.mechanism.chains.interface import ChainSet
from calib.mechanism.chains.pus import PusChains
from calib.mechanism.chains.pus_design import default_pus_design
from calib.mechanism.chains.rss import RssChains
from calib.mechanism.chains.rss_design import rss_design
from calib.mechanism.rotations import matrix_to_quat
from calib.observations.poses import Measurements
from tests.chain_sets import chain_poses, perturbed


@pytest.mark.parametrize(
    ("nominal", "unit"),
    [(PusChains(default_pus_design(), 54), "um"), (RssChains(rss_design()), "urad")],
)
def test_encoder_sigma_is_named_in_the_actuators_unit(nominal: ChainSet, unit: str) -> None:
    true = perturbed(nominal, 2)
    p, R = chain_poses(true, 40, np.random.default_rng(3))
    m = Measurements(p, matrix_to_quat(R), true.inverse_kinematics(p, R))
    given = calib.Noise(1e-5, 5e-5, 2e-6)
    found = calib.identify(nominal.design, m, model=nominal.model, noise=given)
    assert f"encoder sigma 2 {unit}" in found.summary
    # A later campaign weighed by the result's own noise says so, in the same unit.
    (note,) = calib.validate(found, m).notes
    assert note.startswith("noise from the result") and note.endswith(f"encoder sigma 2 {unit}")
