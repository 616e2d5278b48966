"""Checks that real data needs: quaternion order, readings outside the stroke, joints far
from nominal. Each names the row (by its line in the file) or the leg.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from calib.errors import IdentifiabilityError, InputError
from calib.estimation.registration import HANDEYE_MISFIT_LIMIT, handeye_rotation
from calib.files.textfile import csv_line
from calib.mechanism.chains.pus_design import PusDesign
from calib.mechanism.chains.rss_design import RssDesign
from calib.mechanism.design import N_LEGS, Design
from calib.mechanism.fk import forward_kinematics
from calib.mechanism.frames import Frames, platform_in_base
from calib.mechanism.ik import leg_lengths
from calib.mechanism.rotations import quat_to_matrix
from calib.observations.poses import Measurements

Array = NDArray[np.float64]
# Real joint errors are a few per mille of the platform radius; a joint this far from its
# nominal (5 % of the radius) is a swapped or mislabelled encoder column or a wrong file.
FAR_JOINT_FRACTION = 0.05
# Relative misfit of the measured to the legs' relative rotations beyond which the
# orientations are not the platform's (a few per cent is nominal FK error and noise).
MISFIT_LIMIT = HANDEYE_MISFIT_LIMIT
# Readings beyond the stroke by more than this fraction of its length are not a scale
# error of a few per cent but a unit, offset or column mistake.
STROKE_MARGIN = 0.05


def check_quaternion_order(nominal: Design, m: Measurements, source: str) -> None:
    """Raise InputError when the qw..qz columns fit the legs far better read as x, y, z, w.

    In any frame the measured relative rotations between poses must be those of the
    platform (from the nominal forward kinematics of the encoders) turned by one fixed
    rotation (calib.estimation.registration.handeye_rotation). Columns in xyzw order give rotations
    that are not (a permutation of a quaternion's entries is a reflection of it).
    """
    if len(m) < 3:
        return
    fk = forward_kinematics(nominal, m.encoders)
    if not np.all(fk.ok):
        return
    misfit = {}
    for order, columns in (("wxyz", [0, 1, 2, 3]), ("xyzw", [3, 0, 1, 2])):
        try:
            misfit[order] = handeye_rotation(
                quat_to_matrix(m.quaternions[:, columns]), fk.rotations
            )[1]
        except IdentifiabilityError:
            return  # too little rotation to tell; registration says so itself
    # Data that fit misfit by a few per cent (nominal FK errors, tracker noise); other
    # errors (swapped encoder columns) misfit both readings and are left to the fit.
    if misfit["wxyz"] > MISFIT_LIMIT and misfit["xyzw"] < MISFIT_LIMIT / 3:
        raise InputError(
            f"{source}: columns qw,qx,qy,qz look like x,y,z,w order or inverted rotations "
            f"(the relative rotations between poses misfit the legs' by "
            f"{misfit['wxyz']:.0%} read as wxyz, {misfit['xyzw']:.0%} read as xyzw); write "
            "the scalar part first, as the rotation of the target in the tracker frame"
        )


def stroke_warnings(
    nominal: Design | PusDesign | RssDesign, encoders: Array, unit: str = "m"
) -> tuple[str, ...]:
    """One line when encoder readings (n, 6) [`unit`: m, rad for RSS motors] lie outside
    the nominal stroke (beyond the margin)."""
    if nominal.stroke is None:
        return ()
    lo, hi = nominal.stroke
    margin = STROKE_MARGIN * (hi - lo)
    q = encoders
    bad = np.argwhere((q < lo - margin) | (q > hi + margin))
    if not bad.size:
        return ()
    row, leg = int(bad[0, 0]), int(bad[0, 1])
    return (
        f"{bad.shape[0]} encoder reading(s) outside the stroke {lo:g}..{hi:g} {unit} (by "
        f"more than {STROKE_MARGIN:.0%} of it), first at line {csv_line(row)}, column "
        f"q{leg + 1}: {q[row, leg]:.6g} {unit} (units, offset or columns?)",
    )


def duplicate_warnings(m: Measurements, effect: str = "shrink the std") -> tuple[str, ...]:
    """One line when rows repeat exactly: they count as independent measurements and
    `effect` (what that does to the command's figures)."""
    return repeated_rows_warnings(m.data_rows(), effect)


def repeated_rows_warnings(rows: Array, effect: str) -> tuple[str, ...]:
    """duplicate_warnings of the data rows (n, k) of any measurement file."""
    _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    repeats = np.flatnonzero(first[inverse.reshape(-1)] != np.arange(len(rows)))
    if repeats.size == 0:
        return ()
    pairs = ", ".join(
        f"{csv_line(j)} = {csv_line(first[inverse.reshape(-1)[j]])}" for j in repeats[:5]
    )
    return (
        f"{repeats.size} row(s) repeat another exactly (lines {pairs}"
        f"{', ...' if repeats.size > 5 else ''}); repeated rows count as independent "
        f"measurements and {effect} (remove them if they are copies)",
    )


def exact_fit_warning(n_poses: int, model: int) -> str:
    """The warning for residuals without degrees of freedom (as few poses as unknowns);
    `model` of any chain kind (its parameters per chain: model / 6)."""
    k = model // N_LEGS
    return (
        f"{n_poses} poses for {k} parameters per chain leave the residuals no degrees of "
        "freedom: the fit is exact, nothing tests the model or the noise and the std rest "
        f"on the noise figures alone; measure at least {k + 1} poses (bench experiments "
        "require them)"
    )


# The sidecar key of a pose plan (calib.files.plan_csv.METADATA_KEY; not imported: the plan
# modules import the measurement readers this module's callers use).
PLAN_KEY = "plan"


def check_not_a_plan(metadata: Mapping[str, Any], source: str) -> None:
    """Raise InputError when the measurement file's sidecar is a plan's (key "plan").

    A plan holds commanded poses and their nominal IK, not measurements: identifying from
    it gives the nominal back with residuals of round-off and a test that "passes".
    """
    if PLAN_KEY in metadata:
        raise InputError(
            f"{source}: its sidecar has the key {PLAN_KEY!r}: this is a pose plan (commanded "
            "poses and their nominal leg commands), not measurements; measure it (on the "
            "bench: python -m bench run --plan FILE) and identify from the measured file"
        )


class HasJoints(Protocol):
    """The joint centres the far-joint and permutation checks compare: a Design, or any
    chain kind's (JointSet)."""

    @property
    def platform_joints(self) -> Array: ...
    @property
    def base_joints(self) -> Array: ...


@dataclass(frozen=True, eq=False)
class JointSet:
    """a_i (6, 3) and the base-side joints b_i (6, 3) [m] of any chain kind (PUS rail
    origins, RSS motor centres)."""

    platform_joints: Array
    base_joints: Array


def permutation_warnings(nominal: HasJoints, identified: HasJoints) -> tuple[str, ...]:
    """One line when identified legs sit at other legs' nominal joints (permuted q columns).

    A permuted leg order fits exactly (the legs are only relabelled), so no residual shows
    it; the identified joints of column k then coincide with the nominal joints of the leg
    whose length it reads. Leg k "behaves as" leg j when j's nominal joints are within the
    far-joint limit (or a tenth of the distance to leg k's own) and k's own are not.
    """
    moves = permuted_legs(nominal, identified)
    if not moves:
        return ()
    said = ", ".join(f"q{k + 1} behaves as leg {j + 1}'s" for k, j in moves)
    return (
        f"encoder columns look permuted: {said} (the identified joints of each lie at that "
        "leg's nominal joints); reorder the q columns (q_k must read leg k) or check the "
        "leg numbering of the nominal; the result describes the legs relabelled",
    )


def permuted_legs(nominal: HasJoints, identified: HasJoints) -> list[tuple[int, int]]:
    """(k, j) for each identified leg k that sits at nominal leg j's joints (0-based)."""
    radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
    limit = FAR_JOINT_FRACTION * radius
    da = np.linalg.norm(identified.platform_joints[:, None] - nominal.platform_joints[None], axis=2)
    db = np.linalg.norm(identified.base_joints[:, None] - nominal.base_joints[None], axis=2)
    dist = np.maximum(da, db)  # (identified leg, nominal leg) [m]
    moves = []
    for k in range(N_LEGS):
        j = int(np.argmin(dist[k]))
        own = float(dist[k, k])
        if j != k and own > limit and dist[k, j] <= max(limit, 0.1 * own):
            moves.append((k, j))
    return moves


def far_joint_warnings(
    nominal: HasJoints, identified: HasJoints, std: Array | None = None
) -> tuple[str, ...]:
    """One line per leg whose identified joints moved more than FAR_JOINT_FRACTION of the
    platform radius, and (given the parameter std (>= 36,)) more than 4 std: a move the
    poses do not even determine is not evidence of swapped columns. A permutation of the
    legs (permutation_warnings) comes first, in one line naming it."""
    radius = float(np.mean(np.linalg.norm(nominal.platform_joints, axis=1)))
    limit = FAR_JOINT_FRACTION * radius
    out = list(permutation_warnings(nominal, identified))
    permuted = {k for k, _ in permuted_legs(nominal, identified)}  # said in that one line
    for i in (i for i in range(N_LEGS) if i not in permuted):
        da = float(np.linalg.norm(identified.platform_joints[i] - nominal.platform_joints[i]))
        db = float(np.linalg.norm(identified.base_joints[i] - nominal.base_joints[i]))
        if std is not None and np.all(np.isfinite(std[6 * i : 6 * i + 6])):
            sa = float(np.linalg.norm(std[6 * i : 6 * i + 3]))
            sb = float(np.linalg.norm(std[6 * i + 3 : 6 * i + 6]))
            if da <= 4 * sa and db <= 4 * sb:
                continue
        if max(da, db) > limit:
            out.append(
                f"leg {i + 1}: identified joints {da * 1e3:.3g} mm (a) and {db * 1e3:.3g} mm "
                f"(b) from nominal, more than {FAR_JOINT_FRACTION:.0%} of the platform radius "
                f"({limit * 1e3:.3g} mm): swapped encoder columns or a wrong nominal?"
            )
    return tuple(out)


# A measured leg length (L0 + s q) further than this fraction from the length the nominal
# design gives at the measured pose is not a geometric error but a wrong file, unit
# (mm vs m) or leg order: real joint errors are a few per mille of a leg at most.
PLAUSIBLE_LENGTH_MISMATCH = 0.25


def check_consistent(
    design: Design,
    m: Measurements,
    source: str,
    frames: Frames | None = None,
    tracker_options: str = "--frame tracker",
) -> None:
    """Raise InputError when measured leg lengths are implausible for the nominal design.

    With `frames` the measured poses are first taken into the base frame; without, the
    message suggests `tracker_options` (the command's way to read tracker-frame poses).
    """
    measured = design.leg_offsets[None, :] + design.leg_scales[None, :] * m.encoders
    p, R = m.positions, m.rotations
    if frames is not None:
        p, R = platform_in_base(frames, p, R)
    nominal = leg_lengths(design, p, R)
    mismatch = np.abs(measured - nominal) / nominal
    off = mismatch > PLAUSIBLE_LENGTH_MISMATCH
    whole = np.flatnonzero(np.all(off, axis=1))
    if whole.size and whole.size < 0.5 * len(m) and whole[0] <= np.argwhere(off)[0, 0]:
        # Every leg of a row is off while most rows fit: that row's pose columns, not one
        # encoder, are wrong (every row off is a unit or design mismatch, named below).
        row = int(whole[0])
        raise InputError(
            f"{source}: line {csv_line(row)}, columns x..qz: the measured pose is far from "
            "where the legs put the platform (every leg off by more than "
            f"{PLAUSIBLE_LENGTH_MISMATCH:.0%}; a wrong or mistyped pose"
            + (
                f", or poses in the tracker's frame ({tracker_options})?)"
                if frames is None
                else ")"
            )
        )
    bad = np.argwhere(off)
    if bad.size:
        row, leg = int(bad[0, 0]), int(bad[0, 1])  # the first offender in file order
        where = "at the measured pose" if frames is None else "at the registered pose"
        hint = "wrong units, file or leg order?"
        if frames is None:
            hint = (
                "wrong units, file or leg order, or poses in the tracker's frame "
                f"({tracker_options})?"
            )
        raise InputError(
            f"{source}: line {csv_line(row)}, column q{leg + 1}: leg length L0+s*q ="
            f" {measured[row, leg]:.6g} m but the nominal design gives"
            f" {nominal[row, leg]:.6g} m {where} (off by more than"
            f" {PLAUSIBLE_LENGTH_MISMATCH:.0%}; {hint})"
        )


# The start sits within the nominal FK errors (a few mm) of the points; a misfit above
# this fraction of the platform radius is a unit (mm vs m), frame or target mistake.
PLAUSIBLE_START_MISFIT = 0.1


def check_point_misfit(
    design: Design | PusDesign | RssDesign,
    residuals: Array,
    frame: str,
    source: str,
    what: str,
    when: str = "",
) -> None:
    """InputError when point residuals (n, 3m) [m] of `design` (`what` names it) exceed
    PLAUSIBLE_START_MISFIT of its platform radius: no geometry is that far off, the points
    are in another unit or frame, or the targets are wrong."""
    rms = float(np.sqrt(np.mean(residuals**2)))
    radius = float(np.mean(np.linalg.norm(design.platform_joints, axis=1)))
    if rms > PLAUSIBLE_START_MISFIT * radius:
        hint = "wrong units (mm vs m?), wrong targets"
        if frame == "base":
            hint += ", or points in the tracker's frame (--frame tracker)"
        raise InputError(
            f"{source}: the points miss {what} by {rms * 1e3:.4g} mm RMS{when} (more than "
            f"{PLAUSIBLE_START_MISFIT:.0%} of the platform radius): {hint}?"
        )
