"""A plan names the nominal design it was made for; evaluating it for another is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.errors import InputError
from calib.files.plan_csv import read_pose_set, write_plan
from calib.mechanism.design import default_design
from calib.mechanism.fk import home_pose
from calib.mechanism.rotations import rotvec_to_matrix
from calib.planning.candidates import PoseSet


def test_a_plan_for_another_design_is_refused(tmp_path: Path) -> None:
    design = default_design()
    p0, R0 = home_pose(design)
    rng = np.random.default_rng(1)
    poses = PoseSet(
        p0 + rng.uniform(-0.02, 0.02, (8, 3)),
        rotvec_to_matrix(rng.uniform(-0.1, 0.1, (8, 3))) @ R0,
    )
    write_plan(tmp_path / "plan.csv", design, poses, {"seed": 1})
    back = read_pose_set(tmp_path / "plan.csv", design)
    np.testing.assert_array_equal(back.poses.positions, poses.positions)
    other = design.with_theta(design.to_theta(36) + 1e-4)
    with pytest.raises(InputError, match="made for another nominal design"):
        read_pose_set(tmp_path / "plan.csv", other)
