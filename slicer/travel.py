"""Travel planning: long travels retract, lift clear of the printed part, cross, descend, unretract.

All material printed up to layer k lies on or below the surface S + c_k (layers are vertical
offsets of one surface and c grows with k). So the highest printed point under a travel from p
(on layer k) to q is at most c_k + max S along the XY segment; the travel rises to that height
plus the profile's z-hop (capped at the build volume's top), crosses, and descends. Short
connectors within a layer follow the layer surface instead (see ``lift.py``).

Units: mm, mm of filament.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .lift import LiftedPath
from .surfaces import Surface
from .toolpath import MoveKind

FloatArray = NDArray[np.float64]

_SAMPLES = 33  # samples of S along a travel; the chord bound covers what lies between them


@dataclass(frozen=True)
class PlannedPath:
    """The path with travels expanded: the arrays of a Toolpath without feeds.

    ``vertical`` (N-1,) marks the lift and descent moves (they run at the z speed).
    """

    points: FloatArray
    kind: NDArray[np.int8]
    layer: NDArray[np.int32]
    e: FloatArray
    vertical: NDArray[np.bool_]


def max_height_along(surface: Surface, a: FloatArray, b: FloatArray) -> FloatArray:
    """An upper bound of S over each XY segment a -> b ((M, 2) each, mm): (M,) mm."""
    if len(a) == 0:
        return np.zeros(0)
    t = np.linspace(0.0, 1.0, _SAMPLES)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    s = surface.height(pts[..., 0], pts[..., 1]).max(axis=1)
    step = np.hypot(*(b - a).T) / (_SAMPLES - 1)
    return np.asarray(s + surface.max_second_derivative * step**2 / 8.0, dtype=float)


def plan_travels(lifted: LiftedPath, e: FloatArray, surface: Surface, *, z_hop: float,
                 retract_length: float, z_max: float) -> PlannedPath:
    """Replace every long travel with retract, lift, cross, descend, unretract.

    Also prepends the approach to the first point: the job starts ``z_hop`` (at least 1 mm)
    above it and descends. ``e`` (N-1,) is the filament of each move of ``lifted``.
    """
    pts = lifted.points
    n = len(pts) - 1
    if n <= 0:
        empty = np.zeros(0)
        return PlannedPath(np.zeros((0, 3)), empty.astype(np.int8), empty.astype(np.int32),
                           empty, empty.astype(bool))
    long = lifted.long_travel
    li = np.flatnonzero(long)
    p, q = pts[li], pts[li + 1]
    c = p[:, 2] - surface.height(p[:, 0], p[:, 1])  # offset of the layer printed last
    top = c + max_height_along(surface, p[:, :2], q[:, :2])
    zt = np.minimum(np.maximum.reduce([top, p[:, 2], q[:, 2]]) + z_hop, z_max)
    zt = np.maximum(zt, np.maximum(p[:, 2], q[:, 2]))
    retract = retract_length > 0
    seq = 5 if retract else 3
    counts = np.where(long, seq, 1)
    start = np.cumsum(counts) - counts
    total = int(counts.sum())
    out_pts = np.empty((total + 2, 3))
    kind = np.empty(total + 1, dtype=np.int8)
    layer = np.empty(total + 1, dtype=np.int32)
    e_out = np.zeros(total + 1)
    vertical = np.zeros(total + 1, dtype=bool)
    # Move 0: the approach from above the first point.
    out_pts[0] = pts[0]
    out_pts[0, 2] = min(pts[0, 2] + max(z_hop, 1.0), z_max)
    kind[0] = MoveKind.TRAVEL
    layer[0] = lifted.layer[0]
    vertical[0] = True
    s1 = start + 1  # shift by the approach move
    normal = ~long
    out_pts[s1[normal]] = pts[:-1][normal]
    kind[s1[normal]] = lifted.kind[normal]
    layer[s1[normal]] = lifted.layer[normal]
    e_out[s1[normal]] = e[normal]
    b = s1[li]
    up = np.column_stack([p[:, :2], zt])
    over = np.column_stack([q[:, :2], zt])
    seq_pts = [p, p, up, over, q] if retract else [p, up, over]
    seq_kind = ([MoveKind.RETRACT, MoveKind.TRAVEL, MoveKind.TRAVEL, MoveKind.TRAVEL,
                 MoveKind.UNRETRACT] if retract else [MoveKind.TRAVEL] * 3)
    seq_vert = [False, True, False, True, False] if retract else [True, False, True]
    seq_e = [-retract_length, 0.0, 0.0, 0.0, retract_length] if retract else [0.0] * 3
    for j in range(seq):
        out_pts[b + j] = seq_pts[j]
        kind[b + j] = seq_kind[j]
        layer[b + j] = lifted.layer[li]
        vertical[b + j] = seq_vert[j]
        e_out[b + j] = seq_e[j]
    out_pts[-1] = pts[-1]
    return PlannedPath(out_pts, kind, layer, e_out, vertical)
