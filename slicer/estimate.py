"""Print-time estimate from a trapezoidal acceleration model, vectorized over all moves.

Each move accelerates from its entry speed to its feed rate at the acceleration ``a``, cruises,
and decelerates to its exit speed (a triangle when it is too short to reach the feed). The speed
at a junction is the lower of the two feeds scaled by how straight the path goes on
(max(0, cos of the turn angle)), and limited to what either neighbouring move can reach from a
standstill (sqrt(a L)), which stands in for the planner's look-ahead. Zero-length moves
(retractions) take |E| / feed.

Units: mm, mm/s, mm/s^2, s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def move_times(points: FloatArray, feed: FloatArray, e: FloatArray,
               accel: FloatArray) -> FloatArray:
    """Duration (s) of every move.

    Args:
        points: (N, 3) path in mm.
        feed: (N-1,) feed rates in mm/s.
        e: (N-1,) filament per move in mm (sets the time of zero-length moves).
        accel: (N-1,) acceleration of each move in mm/s^2.
    """
    n = len(points) - 1
    if n <= 0:
        return np.zeros(0)
    d = np.diff(points, axis=0)
    length = np.linalg.norm(d, axis=1)
    moving = length > 1e-9
    v = np.maximum(feed, 1e-6)
    unit = np.zeros_like(d)
    unit[moving] = d[moving] / length[moving, None]
    # junction j is between move j and move j + 1
    cos = np.einsum("ij,ij->i", unit[:-1], unit[1:])
    both = moving[:-1] & moving[1:]
    vj = np.where(both, np.minimum(v[:-1], v[1:]) * np.clip(cos, 0.0, 1.0), 0.0)
    reach = np.sqrt(np.minimum(accel[:-1] * length[:-1], accel[1:] * length[1:]))
    vj = np.minimum(vj, reach)
    v0 = np.concatenate([[0.0], vj])
    v1 = np.concatenate([vj, [0.0]])
    a = accel
    d_acc = np.maximum(v * v - v0 * v0, 0.0) / (2 * a)
    d_dec = np.maximum(v * v - v1 * v1, 0.0) / (2 * a)
    cruise = length - d_acc - d_dec
    trap = (v - v0) / a + (v - v1) / a + np.maximum(cruise, 0.0) / v
    vp = np.sqrt(np.maximum((2 * a * length + v0 * v0 + v1 * v1) / 2.0, 0.0))
    vp = np.maximum(vp, np.maximum(v0, v1))
    tri = np.maximum(vp - v0, 0.0) / a + np.maximum(vp - v1, 0.0) / a
    tri = np.maximum(tri, 2 * length / np.maximum(vp + np.maximum(v0, v1), 1e-9))
    t = np.where(cruise >= 0, trap, tri)
    t = np.where(moving, t, np.abs(e) / v)
    return np.asarray(t, dtype=float)
