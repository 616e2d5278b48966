"""Inverse and forward kinematics of every chain kind; UPS chains are calib.mechanism.ik."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import DesignError, WorkspaceError
from calib.mechanism import ik
from calib.mechanism.chains.fk import (
    condition_numbers,
    forward_kinematics,
    forward_kinematics_single,
    home_pose,
    rotation_scale,
)
from calib.mechanism.chains.interface import check_stroke, dense_jacobian
from calib.mechanism.chains.pus_design import PusDesign, default_pus_design
from calib.mechanism.chains.rss import RssChains, wrap
from calib.mechanism.chains.rss_design import RssDesign, rss_design
from calib.mechanism.chains.tangent import from_tangent, tangent_basis, to_tangent
from calib.mechanism.chains.ups import UpsChains
from calib.mechanism.design import default_design
from calib.mechanism.fk import SINGULAR_CONDITION
from calib.mechanism.rotations import pose_error
from tests.chain_sets import chain_poses, nominal_sets, perturbed, size

SETS = nominal_sets()


def test_ups_chains_give_ik_numbers_exactly() -> None:
    design = default_design().with_theta(perturbed(UpsChains(default_design(), 48), 3).to_theta())
    chains = UpsChains(design, 48)
    p, R = chain_poses(chains, 20, np.random.default_rng(3))
    q = ik.inverse_kinematics(design, p, R) + 1e-4
    np.testing.assert_array_equal(chains.residuals(p, R, q), ik.residuals(design, p, R, q))
    np.testing.assert_array_equal(chains.pose_jacobian(p, R, q), -ik.inverse_jacobian(design, p, R))
    np.testing.assert_array_equal(
        dense_jacobian(chains, p, R, q), ik.residual_jacobian(design, p, R, 48, q)
    )
    np.testing.assert_array_equal(
        chains.inverse_kinematics(p, R), ik.inverse_kinematics(design, p, R)
    )


@pytest.mark.parametrize("name", sorted(SETS))
def test_inverse_kinematics_closes_every_loop(name: str) -> None:
    chains = perturbed(SETS[name], 4)
    p, R = chain_poses(chains, 50, np.random.default_rng(4))
    q = chains.inverse_kinematics(p, R)
    # |d| is computed to ~2 eps L; the roots' square root adds a few ulps of L.
    np.testing.assert_allclose(chains.residuals(p, R, q), 0.0, rtol=0, atol=16 * 2.2e-16 * 2)


@pytest.mark.parametrize("name", sorted(SETS))
def test_forward_kinematics_inverts_inverse_kinematics(name: str) -> None:
    chains = perturbed(SETS[name], 5)
    p, R = chain_poses(chains, 50, np.random.default_rng(5))
    result = forward_kinematics(chains, chains.inverse_kinematics(p, R)).raise_on_failure()
    err = pose_error(result.positions, result.rotations, p, R)
    # Newton stops at a residual below 1e-13 m; the pose is off by at most cond(dr/dx)
    # (rotations scaled by the size, ~10..100 here) times that.
    assert np.abs(err[:, :3]).max() <= 1e-11 * size(chains) / 0.3
    assert np.abs(err[:, 3:]).max() <= 1e-11 / 0.3
    one_p, one_R = forward_kinematics_single(
        chains, chains.inverse_kinematics(p[:1], R[:1])[0], p[1], R[1]
    )
    np.testing.assert_allclose(one_p, result.positions[0], rtol=0, atol=1e-12 * size(chains) / 0.3)
    np.testing.assert_allclose(one_R, result.rotations[0], rtol=0, atol=1e-12 / 0.3)


def test_rss_takes_the_crank_assembly_with_the_smaller_angle() -> None:
    chains = RssChains(rss_design())
    p, R = chain_poses(chains, 30, np.random.default_rng(6))
    q = chains.inverse_kinematics(p, R)
    d = chains.design
    # The other assembly: reflect the crank about the line from b to the projected joint.
    u, v = d.crank_basis()
    d0 = ik.rotate_points(d.platform_joints, R) + p[:, None] - d.motor_centres
    centre = np.arctan2(np.einsum("nik,ik->ni", d0, v), np.einsum("nik,ik->ni", d0, u))
    phi = q + d.crank_offsets
    other = wrap(2 * centre - phi)
    np.testing.assert_allclose(chains.residuals(p, R, wrap(other - d.crank_offsets)), 0.0,
                               atol=1e-12)  # fmt: skip
    assert np.all(np.abs(wrap(phi)) <= np.abs(other))


def test_unreachable_pose_names_the_leg() -> None:
    for chains in (SETS["pus"], SETS["rss"]):
        p0, R0 = home_pose(chains)
        far = p0 + np.array([5.0 * size(chains), 0.0, 0.0])
        expected = r"pose index 1: leg [1-6] cannot reach its platform joint \(.*; 1 of 2 poses"
        with pytest.raises(WorkspaceError, match=expected):
            chains.inverse_kinematics(np.stack([p0, far]), np.stack([R0, R0]))


def test_stroke_check_names_pose_and_leg() -> None:
    chains = SETS["pus"]
    q = np.full((3, 6), 0.1)
    q[2, 4] = 0.25
    with pytest.raises(WorkspaceError, match=r"pose index 2: leg 5 needs q = 0.25 m, outside"):
        check_stroke(chains, q, "m")
    check_stroke(chains, q[:2], "m")


def test_tangent_chart_round_trip_and_basis() -> None:
    rng = np.random.default_rng(7)
    e0 = rng.normal(size=(6, 3))
    e0 /= np.linalg.norm(e0, axis=1)[:, None]
    t1, t2 = tangent_basis(e0)
    for a, b in ((t1, t2), (t1, e0), (t2, e0)):
        np.testing.assert_allclose(np.einsum("ik,ik->i", a, b), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.cross(e0, t1), t2, atol=1e-15)
    c = rng.normal(0.0, 0.3, (6, 2))
    np.testing.assert_allclose(to_tangent(e0, from_tangent(e0, c), "e"), c, atol=1e-14)
    with pytest.raises(DesignError, match="e: chain 2 is 90 deg or more"):
        to_tangent(e0, np.where(np.arange(6)[:, None] == 1, -e0, e0), "e")


def test_designs_refuse_bad_fields_naming_them() -> None:
    pus = default_pus_design()
    e = np.array(pus.rail_directions)
    e[3] *= 1.5
    with pytest.raises(DesignError, match=r"rail_directions: leg 4 has length 1\.5, not a unit"):
        PusDesign(pus.rail_origins, e, pus.rod_lengths, pus.platform_joints)
    rss = rss_design()
    k = np.array(rss.crank_references)
    k[2] = rss.motor_axes[2]
    with pytest.raises(DesignError, match="crank_references: leg 3 is zero or along its motor"):
        RssDesign(rss.motor_centres, rss.motor_axes, k, rss.crank_lengths, rss.crank_offsets,
                  rss.rod_lengths, rss.platform_joints)  # fmt: skip
    with pytest.raises(DesignError, match=r"stroke: wider than 6\.28"):
        RssDesign(rss.motor_centres, rss.motor_axes, rss.crank_references, rss.crank_lengths,
                  rss.crank_offsets, rss.rod_lengths, rss.platform_joints, (-4.0, 4.0))  # fmt: skip
    with pytest.raises(DesignError, match="rod_lengths: leg 1 has non-positive length"):
        PusDesign(pus.rail_origins, pus.rail_directions, -pus.rod_lengths, pus.platform_joints)


def test_rss_parameter_steps_refuse_what_construction_refuses() -> None:
    """with_theta checks a stepped design without construction's copies, with its errors,
    and its arrays are read-only, not the caller's theta."""
    chains = RssChains(rss_design())
    theta = chains.to_theta()
    stepped = chains.with_theta(theta)
    theta[0] += 1.0
    assert stepped.design.platform_joints[0, 0] == chains.design.platform_joints[0, 0]
    with pytest.raises(ValueError, match="read-only"):
        stepped.design.rod_lengths[0] = 1.0
    # Construction from a stepped design's own values changes no bit (files round-trip).
    d = chains.with_theta(chains.to_theta() + 1e-3).design
    again = RssDesign(d.motor_centres, d.motor_axes, d.crank_references, d.crank_lengths,
                      d.crank_offsets, d.rod_lengths, d.platform_joints, d.stroke)  # fmt: skip
    for name in ("motor_centres", "motor_axes", "crank_lengths", "crank_offsets", "rod_lengths",
                 "platform_joints", "crank_references"):  # fmt: skip
        np.testing.assert_array_equal(getattr(again, name), getattr(d, name))
    cases = [
        (10, -1.0, "rod_lengths: leg 1 has non-positive length"),
        (11 + 8, -0.1, "crank_lengths: leg 2 has non-positive length"),
        (22 + 2, np.nan, r"platform_joints: non-finite value at index \(2, 2\)"),
        (33 + 3, np.inf, r"motor_centres: non-finite value at index \(3, 0\)"),
    ]
    for index, value, message in cases:
        bad = chains.to_theta()
        bad[index] = value
        with pytest.raises(DesignError, match=message):
            chains.with_theta(bad)
    same = chains.to_theta()
    same[3:6] = chains.design.motor_centres[1]  # chain 1's motor centre on chain 2's
    with pytest.raises(DesignError, match="motor_centres: joints of legs 1 and 2 coincide"):
        chains.with_theta(same)
    # A motor axis turned onto its crank reference (chart coordinate along it: tan 90 deg
    # is out of reach, 1e5 is 10 urad from it).
    k = chains.design.crank_references[4]
    t = np.stack(tangent_basis(chains.design.motor_axes), axis=1)[4]
    along = chains.to_theta()
    along[44 + 6 : 44 + 8] = 1e5 * (t @ k) / np.linalg.norm(t @ k)
    with pytest.raises(DesignError, match="crank_references: leg 5 is zero or along its motor"):
        chains.with_theta(along)


@pytest.mark.parametrize("name", sorted(SETS))
def test_condition_numbers_are_numpys_scaled_ones(name: str) -> None:
    chains = perturbed(SETS[name], 14)
    p, R = chain_poses(chains, 10, np.random.default_rng(14))
    q = chains.inverse_kinematics(p, R)
    J = chains.pose_jacobian(p, R, q)
    J[..., 3:] /= rotation_scale(chains)
    expected = np.linalg.cond(J, 1)
    np.testing.assert_allclose(condition_numbers(chains, p, R, q), expected, rtol=1e-12)
    assert np.all(expected < SINGULAR_CONDITION)
