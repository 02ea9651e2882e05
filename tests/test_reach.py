"""Reach: the build volume, and the Dobot Magician's inverse kinematics within joint limits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camber.host import profiles
from camber.slicer import reach
from camber.slicer.clearance import check_toolpath
from camber.slicer.profile import Profile
from camber.slicer.surfaces import Planar
from camber.slicer.toolpath import MoveKind, Toolpath


def path_through(points: list[tuple[float, float, float]]) -> Toolpath:
    pts = np.asarray(points, dtype=float)
    n = len(pts) - 1
    return Toolpath(pts, np.full(n, MoveKind.TRAVEL, dtype=np.int8),
                    np.zeros(n, dtype=np.int32), np.zeros(n), np.full(n, 50.0))


@pytest.fixture(scope="module")
def arm() -> Profile:
    return profiles.load("dobot-magician")


@settings(max_examples=60, deadline=None)
@given(st.floats(-80, 80), st.floats(5, 80), st.floats(0, 90))
def test_inverse_of_forward_is_identity(j1: float, j2: float, j3: float) -> None:
    prof = profiles.load("dobot-magician")
    joints = np.array([[j1, j2, j3]])
    tip = reach.arm_forward(joints, prof)
    angles, stretch = reach.arm_joints(tip, prof)
    assert stretch[0] == pytest.approx(0.0, abs=1e-9)
    # one of the two elbow solutions is the one we started from
    err = np.abs(angles[:, 0, :] - joints[0]).max(axis=1)
    assert err.min() < 1e-6
    assert np.allclose(reach.arm_forward(angles[:, 0, :], prof), tip, atol=1e-6)


def test_magician_known_pose(arm: Profile) -> None:
    """J2 = 0 (rear arm vertical), J3 = 0 (forearm level): wrist at (147, 135) in (r, z)."""
    tip = reach.arm_forward(np.array([[0.0, 0.0, 0.0]]), arm)[0]
    off_r, off_z = arm.arm.head_offset if arm.arm else (0.0, 0.0)
    assert tip == pytest.approx([147 + off_r, 0.0, 135 + off_z])
    tip = reach.arm_forward(np.array([[90.0, 90.0, 0.0]]), arm)[0]
    assert tip == pytest.approx([0.0, 135 + 147 + off_r, off_z], abs=1e-9)


def test_cube_at_bed_centre_is_reachable(arm: Profile) -> None:
    cx, cy = arm.bed_center
    z0 = arm.bed_z
    corners = [(cx + dx, cy + dy, z0 + dz) for dx in (-10, 10) for dy in (-10, 10)
               for dz in (0, 20)]
    assert check_toolpath(path_through(corners), arm, Planar()).ok


def test_out_of_reach_points_are_named(arm: Profile) -> None:
    cx, cy = arm.bed_center
    # straight up over the bed centre near the top of the volume: J2 would have to lean back
    rep = check_toolpath(path_through([(cx, cy, arm.bed_z), (cx, cy, 95.0)]), arm, Planar())
    assert not rep.ok
    assert {v.what for v in rep.violations} & {"joint J2", "joint J3", "joint J3-J2"}
    v = rep.violations[0]
    assert v.unit == "deg" and v.amount > 0 and v.z == pytest.approx(95.0)
    # far beyond both links: "arm reach" in mm, plus the build volume
    far = check_toolpath(path_through([(cx, cy, arm.bed_z), (cx + 400, cy, 0.0)]), arm,
                         Planar())
    whats = {v.what: v for v in far.violations}
    assert "arm reach" in whats and whats["arm reach"].unit == "mm"
    assert whats["build volume x"].amount == pytest.approx(cx + 400 - arm.build_volume.x.max)


def test_coupled_limit(arm: Profile) -> None:
    """A pose with J2 and J3 each in range but J3 - J2 past the coupled limit is refused."""
    lim = arm.arm.joint_limits if arm.arm else None
    assert lim is not None and lim.j3_minus_j2 is not None
    j2 = 80.0
    j3 = j2 + lim.j3_minus_j2.min - 5.0  # J3 - J2 five degrees past the coupled minimum
    assert lim.j3.min <= j3 <= lim.j3.max
    tip = reach.arm_forward(np.array([[0.0, j2, j3]]), arm)
    angles, _ = reach.arm_joints(tip, arm)
    ex = reach.joint_excess(angles, arm)
    best = int(np.argmin(ex.sum(axis=2)[:, 0]))
    assert ex[best, 0, 3] == pytest.approx(5.0, abs=1e-6)
    assert ex[best, 0, :3].max() == 0.0


def test_build_volume_on_gantry() -> None:
    prof = profiles.load("marlin-generic")
    rep = check_toolpath(path_through([(10, 10, 1), (230, 10, 1), (230, -5, 260)]), prof,
                         Planar())
    got = {v.what: v.amount for v in rep.violations}
    assert got["build volume x"] == pytest.approx(10.0)
    assert got["build volume y"] == pytest.approx(5.0)
    assert got["build volume z"] == pytest.approx(10.0)
    assert check_toolpath(path_through([(10, 10, 1), (200, 200, 240)]), prof, Planar()).ok


@settings(max_examples=40, deadline=None)
@given(st.floats(-85, 85), st.floats(2, 83), st.floats(-8, 93), st.floats(0.5, 20))
def test_joint_excess_matches_the_pose(j1: float, j2: float, j3: float, past: float) -> None:
    """A pose within every limit is reachable; the same pose with J1 pushed past its limit is
    refused by that many degrees (J1 has one solution, so the amount is exact)."""
    prof = profiles.load("dobot-magician")
    lim = prof.arm.joint_limits if prof.arm else None
    assert lim is not None and lim.j3_minus_j2 is not None
    if not lim.j3_minus_j2.min <= j3 - j2 <= lim.j3_minus_j2.max:
        return
    inside = reach.arm_forward(np.array([[j1, j2, j3]]), prof)
    angles, stretch = reach.arm_joints(inside, prof)
    ex = reach.joint_excess(angles, prof)
    assert stretch[0] == 0 and ex.sum(axis=2).min() == pytest.approx(0.0, abs=1e-9)
    outside = reach.arm_forward(np.array([[lim.j1.max + past, j2, j3]]), prof)
    angles, _ = reach.arm_joints(outside, prof)
    ex = reach.joint_excess(angles, prof)
    best = int(np.argmin(ex.sum(axis=2)[:, 0]))
    assert ex[best, 0, 0] == pytest.approx(past, abs=1e-6)
