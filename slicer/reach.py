"""Reach: every position of a job within the machine's build volume and, for arms, within the
joint limits (inverse kinematics of the Dobot Magician).

Units: mm, degrees.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .clearance import MERGE_GAP, Violation, merge_runs
from .profile import Profile
from .toolpath import Toolpath

FloatArray = NDArray[np.float64]

#: Slack on the build volume (mm), for rounding in G-code output.
VOLUME_SLACK = 1e-6


def point_moves(toolpath: Toolpath) -> NDArray[np.int64]:
    """(N,) the move each point belongs to: point j ends move j - 1 (point 0 starts move 0)."""
    n = len(toolpath.points)
    return np.maximum(np.arange(n, dtype=np.int64) - 1, 0)


def volume_excess(points: FloatArray, profile: Profile) -> FloatArray:
    """(N, 3) how far (mm, >= 0) each point lies outside the build volume along x, y, z."""
    v = profile.build_volume
    lo = np.array([v.x.min, v.y.min, v.z.min])
    hi = np.array([v.x.max, v.y.max, v.z.max])
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.asarray(np.maximum(np.maximum(lo - p, p - hi), 0.0), dtype=float)


def check_volume(toolpath: Toolpath, profile: Profile) -> list[Violation]:
    """Every point (travel lifts included) inside the build volume; one record per run and axis."""
    pts = toolpath.points
    if len(pts) == 0:
        return []
    excess = volume_excess(pts, profile)
    moves = point_moves(toolpath)
    out: list[Violation] = []
    for axis, name in enumerate("xyz"):
        bad = np.flatnonzero(excess[:, axis] > VOLUME_SLACK)
        out += merge_runs(moves[bad], excess[bad, axis], pts[bad], toolpath,
                          f"build volume {name}", "mm", gap=MERGE_GAP)
    return out


def check_reach(toolpath: Toolpath, profile: Profile) -> list[Violation]:
    """Build volume for every machine; joint limits too when the profile has an arm."""
    out = check_volume(toolpath, profile)
    if profile.arm is not None and len(toolpath.points):
        out += check_arm(toolpath, profile)
    return sorted(out, key=lambda v: (v.move, v.what))


def arm_joints(points: FloatArray, profile: Profile) -> tuple[FloatArray, FloatArray]:
    """Inverse kinematics of the Dobot Magician for nozzle-tip positions.

    The model (Dobot's own convention): J1 turns the arm about the vertical axis
    (J1 = atan2(y, x)); J2 is the rear arm's angle from vertical, forward positive; J3 is the
    forearm's angle below horizontal (the parallelogram keeps the wrist level, so J3 is absolute,
    not relative to the rear arm). The wrist is then at radius
    ``L1 sin J2 + L2 cos J3`` and height ``L1 cos J2 - L2 sin J3`` (origin on the J1 axis at the
    J2 joint's height), and the tip at the wrist plus ``head_offset`` (radial, vertical).

    Both elbow solutions are computed; the caller picks the one that violates least.

    Args:
        points: (N, 3) nozzle-tip positions (mm) in the arm's frame.
        profile: an arm profile.

    Returns:
        (angles, stretch): angles (2, N, 3) in degrees, [solution, point, (J1, J2, J3)];
        stretch (N,) how far (mm, >= 0) the wrist lies outside the annulus the two links can
        reach (|L1 - L2| <= distance <= L1 + L2). Where stretch > 0 the angles are those of the
        nearest reachable point on the same ray.
    """
    arm = profile.arm
    if arm is None:
        raise ValueError("profile has no arm")
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    l1, l2 = float(arm.rear_arm), float(arm.forearm)
    j1 = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    rw = np.hypot(p[:, 0], p[:, 1]) - arm.head_offset[0]
    zw = p[:, 2] - arm.head_offset[1]
    d = np.hypot(rw, zw)
    dmin, dmax = abs(l1 - l2), l1 + l2
    stretch = np.maximum(np.maximum(d - dmax, dmin - d), 0.0)
    dc = np.clip(d, max(dmin, 1e-9), dmax)
    # angle at the shoulder between the wrist ray and the rear arm (law of cosines)
    cos_a = np.clip((l1 * l1 + dc * dc - l2 * l2) / (2.0 * l1 * dc), -1.0, 1.0)
    alpha = np.arccos(cos_a)
    ray = np.arctan2(zw, rw)
    out = np.empty((2, len(p), 3))
    for s, sign in enumerate((1.0, -1.0)):  # elbow up (the Magician's), elbow down
        phi2 = ray + sign * alpha  # rear arm elevation from horizontal
        ex, ez = l1 * np.cos(phi2), l1 * np.sin(phi2)
        wx, wz = dc * np.cos(ray), dc * np.sin(ray)
        phi3 = np.arctan2(wz - ez, wx - ex)  # forearm elevation from horizontal
        out[s, :, 0] = j1
        out[s, :, 1] = 90.0 - np.degrees(phi2)
        out[s, :, 2] = -np.degrees(phi3)
    return out, np.asarray(stretch, dtype=float)


def arm_forward(joints: FloatArray, profile: Profile) -> FloatArray:
    """Forward kinematics: (N, 3) joint angles (J1, J2, J3) in degrees -> (N, 3) tip (mm)."""
    arm = profile.arm
    if arm is None:
        raise ValueError("profile has no arm")
    j = np.radians(np.asarray(joints, dtype=float).reshape(-1, 3))
    r = arm.rear_arm * np.sin(j[:, 1]) + arm.forearm * np.cos(j[:, 2]) + arm.head_offset[0]
    z = arm.rear_arm * np.cos(j[:, 1]) - arm.forearm * np.sin(j[:, 2]) + arm.head_offset[1]
    return np.stack([r * np.cos(j[:, 0]), r * np.sin(j[:, 0]), z], axis=1)


def joint_excess(angles: FloatArray, profile: Profile) -> FloatArray:
    """(..., 4) degrees (>= 0) past each limit: J1, J2, J3 and the coupled J3 - J2 limit.

    The coupled limit (the parallelogram linkage stops J3 - J2 from growing without bound) is
    an approximation: no source gives it, the profile's range is read from the published
    working envelope.
    """
    assert profile.arm is not None
    lim = profile.arm.joint_limits
    a = np.asarray(angles, dtype=float)
    ranges = [lim.j1, lim.j2, lim.j3]
    cols = [np.maximum(np.maximum(rg.min - a[..., i], a[..., i] - rg.max), 0.0)
            for i, rg in enumerate(ranges)]
    if lim.j3_minus_j2 is not None:
        diff = a[..., 2] - a[..., 1]
        cols.append(np.maximum(np.maximum(lim.j3_minus_j2.min - diff,
                                          diff - lim.j3_minus_j2.max), 0.0))
    else:
        cols.append(np.zeros(a.shape[:-1]))
    return np.stack(cols, axis=-1)


JOINT_NAMES = ("joint J1", "joint J2", "joint J3", "joint J3-J2")


def check_arm(toolpath: Toolpath, profile: Profile) -> list[Violation]:
    """Every point of the job within the arm's link lengths and joint limits.

    A point the links cannot reach at all is reported as "arm reach" in mm; otherwise the
    elbow solution with the smaller total excess is taken and each joint past its range is
    reported in degrees.
    """
    pts = toolpath.points
    angles, stretch = arm_joints(pts, profile)
    excess = joint_excess(angles, profile)  # (2, N, 4)
    best = np.argmin(excess.sum(axis=2), axis=0)
    ex = excess[best, np.arange(len(pts))]  # (N, 4)
    moves = point_moves(toolpath)
    out: list[Violation] = []
    far = np.flatnonzero(stretch > VOLUME_SLACK)
    out += merge_runs(moves[far], stretch[far], pts[far], toolpath, "arm reach", "mm",
                      gap=MERGE_GAP)
    near = stretch <= VOLUME_SLACK
    for i, name in enumerate(JOINT_NAMES):
        bad = np.flatnonzero(near & (ex[:, i] > 1e-6))
        out += merge_runs(moves[bad], ex[bad, i], pts[bad], toolpath, name, "deg",
                          gap=MERGE_GAP)
    return out
