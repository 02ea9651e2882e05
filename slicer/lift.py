"""Lifting the 2-D layer paths onto their layer surfaces z = S(x, y) + c_k.

Every segment that is printed or travelled along the surface is subdivided adaptively: the
lifted chord of an XY segment departs from the true curve by its midpoint sag
|S(mid) - (S(a) + S(b)) / 2| (for the quadratic family exactly |S''| l^2 / 8, S'' taken along the
segment), so a segment is cut into n = ceil(sqrt(sag / tol)) equal pieces, each with a sag of at
most ``tol``. Flat stretches (planar layers, the straight direction of a cylinder) stay one piece.

Long travels (connectors longer than ``comb_max`` and every move between layers) are not
subdivided here; ``travel.py`` replaces them with a retract, lift, cross, descend, unretract.

Units: mm.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from .surfaces import Surface
from .toolpath import MoveKind
from .toolpaths import LayerPaths

FloatArray = NDArray[np.float64]

#: Default chord tolerance of the lifted path (mm).
DEFAULT_TOLERANCE = 0.01


@dataclass(frozen=True)
class LiftedPath:
    """The whole job's paths on their surfaces, before travel planning and flow.

    Attributes:
        points: (N, 3) float64 mm.
        kind: (N-1,) int8 MoveKind per move (connectors are TRAVEL).
        layer: (N-1,) int32 layer index of each move (a move between layers belongs to the
            layer it goes to).
        long_travel: (N-1,) bool, travels that must retract and lift over the part.
    """

    points: FloatArray
    kind: NDArray[np.int8]
    layer: NDArray[np.int32]
    long_travel: NDArray[np.bool_]


def subdivision_counts(surface: Surface, a: FloatArray, b: FloatArray,
                       tol: float) -> NDArray[np.int64]:
    """Pieces per XY segment a -> b ((M, 2) each, mm) so that no lifted chord sags over ``tol``."""
    if len(a) == 0:
        return np.zeros(0, dtype=np.int64)
    mid = 0.5 * (a + b)
    sag = np.abs(surface.height(mid[:, 0], mid[:, 1])
                 - 0.5 * (surface.height(a[:, 0], a[:, 1]) + surface.height(b[:, 0], b[:, 1])))
    n = np.ceil(np.sqrt(sag / tol) - 1e-9)
    return np.maximum(n, 1).astype(np.int64)


def subdivide(xy: FloatArray, counts: NDArray[np.int64]) -> tuple[FloatArray,
                                                                    NDArray[np.int64]]:
    """Split segment i of the polyline ``xy`` (P, 2) into counts[i] equal pieces.

    Returns the new points (sum(counts) + 1, 2) and, for each new segment, the index of the
    segment it came from (sum(counts),).
    """
    n_seg = len(xy) - 1
    if n_seg <= 0:
        return xy.copy(), np.zeros(0, dtype=np.int64)
    src = np.repeat(np.arange(n_seg), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    t = (np.arange(len(src)) - first) / counts[src]
    a = xy[:-1][src]
    d = (xy[1:] - xy[:-1])[src]
    pts = np.empty((len(src) + 1, 2))
    pts[:-1] = a + t[:, None] * d
    pts[-1] = xy[-1]
    return pts, src


def _inside(xy: FloatArray, seg_layer: NDArray[np.int32], which: NDArray[np.bool_],
            regions: dict[int, BaseGeometry]) -> NDArray[np.bool_]:
    """For the segments xy[i] -> xy[i+1] marked in ``which``: does the straight XY line lie
    inside ``regions[seg_layer[i]]``? (N-1,) bool, False where not asked."""
    out = np.zeros(len(xy) - 1, dtype=bool)
    idx = np.flatnonzero(which)
    if len(idx) == 0:
        return out
    lines = shapely.linestrings(np.stack([xy[idx], xy[idx + 1]], axis=1))
    lay = seg_layer[idx]
    bounds = np.flatnonzero(np.r_[True, lay[1:] != lay[:-1], True])
    for a, b in itertools.pairwise(bounds.tolist()):  # one vectorized test per layer
        region = regions.get(int(lay[a]))
        if region is not None and not region.is_empty:
            out[idx[a:b]] = shapely.covered_by(lines[a:b], region)
    return out


def lift(layer_paths: Sequence[LayerPaths], offsets: FloatArray, surface: Surface,
         tol: float = DEFAULT_TOLERANCE, comb_max: float = 3.0,
         comb_inside: bool = True) -> LiftedPath:
    """Join all layers into one path, subdivide and lift it onto z = S(x, y) + c_k.

    ``offsets`` (L,) are the layers' c_k (mm). A connector travel within a layer follows the
    layer surface without retracting (as slicers' combing does) when it is no longer than
    ``comb_max`` (mm) or (``comb_inside``) when its straight XY line stays inside that layer's
    ``LayerPaths.comb`` area (inside the outer wall). Since every earlier layer lies
    below the current surface, such a travel never dips into printed material by more than
    ``tol``. Other travels are long: ``travel.py`` lifts them over the part.
    """
    used = [lp for lp in layer_paths if not lp.empty]
    if not used:
        return LiftedPath(np.zeros((0, 3)), np.zeros(0, dtype=np.int8),
                          np.zeros(0, dtype=np.int32), np.zeros(0, dtype=bool))
    xy = np.concatenate([lp.xy for lp in used])
    point_layer = np.concatenate([np.full(len(lp.xy), lp.k, dtype=np.int32) for lp in used])
    kinds: list[NDArray[np.int8]] = []
    for i, lp in enumerate(used):
        if i:
            kinds.append(np.array([MoveKind.TRAVEL], dtype=np.int8))
        kinds.append(lp.kind)
    kind = np.concatenate(kinds).astype(np.int8)
    seg_layer = point_layer[1:]
    between = point_layer[1:] != point_layer[:-1]
    d = np.diff(xy, axis=0)
    xy_len = np.hypot(d[:, 0], d[:, 1])
    long = (kind == MoveKind.TRAVEL) & (between | (xy_len > comb_max))
    if comb_inside:
        combs = {lp.k: lp.comb for lp in used if lp.comb is not None}
        long &= ~_inside(xy, seg_layer, long & ~between, combs)
    counts = subdivision_counts(surface, xy[:-1], xy[1:], tol)
    counts[long] = 1
    pts2, src = subdivide(xy, counts)
    p_layer = np.append(point_layer[:-1][src], point_layer[-1])
    z = surface.height(pts2[:, 0], pts2[:, 1]) + np.asarray(offsets, dtype=float)[p_layer]
    points = np.column_stack([pts2, z])
    return LiftedPath(points, kind[src], seg_layer[src].astype(np.int32), long[src])
