"""The simulator's own kinematics of the Dobot Magician (not the slicer's).

Frame: origin on the J1 axis at the height of the J2 joint, x forward, z up (mm). J2 is the rear
arm's angle from vertical (forward positive), J3 the forearm's angle below horizontal (degrees).
The head sits `head_radial` mm further out and `head_vertical` mm higher than the wrist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .profile import ArmGeometry

# Dobot alarm codes (Dobot Magician communication protocol, alarm list).
ALARM_PLAN_INV_CALC = 0x11  # inverse kinematics: no solution (target out of the workspace)
ALARM_PLAN_INV_LIMIT = 0x12  # inverse kinematics: solution beyond the joint limits


@dataclass(frozen=True)
class Joints:
    """Joint angles in degrees."""

    j1: float
    j2: float
    j3: float


def forward(arm: ArmGeometry, j: Joints) -> tuple[float, float, float]:
    """Head position (x, y, z) in mm for joint angles `j` in degrees."""
    a, b, c = (math.radians(v) for v in (j.j1, j.j2, j.j3))
    radial = arm.rear_arm * math.sin(b) + arm.forearm * math.cos(c) + arm.head_radial
    z = arm.rear_arm * math.cos(b) - arm.forearm * math.sin(c) + arm.head_vertical
    return radial * math.cos(a), radial * math.sin(a), z


def inverse(arm: ArmGeometry, x: float, y: float, z: float) -> tuple[Joints | None, int]:
    """Joint angles for head position (x, y, z) mm: (joints, 0), or (None, alarm code)."""
    j1 = math.degrees(math.atan2(y, x))
    r = math.hypot(x, y) - arm.head_radial
    h = z - arm.head_vertical
    l1, l2 = arm.rear_arm, arm.forearm
    d2 = r * r + h * h
    s = (d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if not -1.0 <= s <= 1.0 or math.hypot(x, y) < 1e-9:
        return None, ALARM_PLAN_INV_CALC
    c = math.asin(s)  # J2 - J3 (the elbow-up branch, the only one the linkage allows)
    p, q = l1 + l2 * math.sin(c), l2 * math.cos(c)
    j2 = math.atan2(r, h) - math.atan2(q, p)
    j3 = j2 - c
    joints = Joints(j1, math.degrees(j2), math.degrees(j3))
    if not within_limits(arm, joints):
        return None, ALARM_PLAN_INV_LIMIT
    return joints, 0


def within_limits(arm: ArmGeometry, j: Joints, tol: float = 1e-6) -> bool:
    """True when every joint and the J3 - J2 coupling are inside their ranges (degrees)."""
    checks = ((j.j1, arm.j1), (j.j2, arm.j2), (j.j3, arm.j3), (j.j3 - j.j2, arm.j3_minus_j2))
    return all(lo - tol <= v <= hi + tol for v, (lo, hi) in checks)


def reachable(arm: ArmGeometry, x: float, y: float, z: float) -> bool:
    """True when the head can reach (x, y, z) mm within the joint limits."""
    return inverse(arm, x, y, z)[0] is not None
