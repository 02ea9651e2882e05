"""Conforming refinement of a triangle mesh until a slicing surface is flat over every facet.

After shearing (z' = z - S(x, y)) each facet is replaced by the plane through its sheared
corners. For a surface whose second directional derivative is bounded by K (1/mm), the sheared
facet departs from the true sheared surface by at most K l^2 / 6, where l is the facet's longest
XY edge (linear interpolation error on a triangle: K/2 * sum_{i<j} lambda_i lambda_j |v_i - v_j|^2
<= K l^2 / 6; along an edge it is the familiar K l^2 / 8). Edges longer in XY than
sqrt(6 tol / K) are bisected; the split is decided per edge, so both facets of an edge split it
at the same midpoint and the mesh stays conforming (no T-junctions: chaining by edges stays exact).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

# Local corner indices 0, 1, 2 = a, b, c; 3, 4, 5 = midpoints of ab, bc, ca.
# For each split pattern (bit 0: ab, bit 1: bc, bit 2: ca) the sub-triangles, all
# counter-clockwise like their parent.
_TEMPLATES: dict[int, list[tuple[int, int, int]]] = {
    0: [(0, 1, 2)],
    1: [(0, 3, 2), (3, 1, 2)],
    2: [(0, 1, 4), (0, 4, 2)],
    4: [(0, 1, 5), (5, 1, 2)],
    3: [(3, 1, 4), (0, 3, 4), (0, 4, 2)],
    5: [(0, 3, 5), (3, 1, 2), (3, 2, 5)],
    6: [(4, 2, 5), (0, 1, 4), (0, 4, 5)],
    7: [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)],
}


def max_edge_for(curvature: float, tol: float) -> float:
    """The longest XY edge (mm) over which a surface with second derivative bound `curvature`
    (1/mm) stays within `tol` (mm) of a facet's plane; infinity for a flat surface."""
    if curvature <= 0.0:
        return math.inf
    return math.sqrt(6.0 * tol / curvature)


def unique_edges(faces: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Distinct edges of a mesh.

    Args:
        faces: (F, 3) vertex indices.

    Returns:
        edges: (E, 2) vertex indices, smaller first.
        face_edges: (F, 3) index into `edges` of edge i = (corner i, corner i+1) of each facet.
    """
    pairs = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    n = int(faces.max()) + 1 if len(faces) else 1
    key = lo * n + hi
    ukey, inverse = np.unique(key, return_inverse=True)
    edges = np.stack([ukey // n, ukey % n], axis=1).astype(np.int64)
    return edges, inverse.reshape(-1, 3).astype(np.int64)


def refine(vertices: NDArray[np.float64], faces: NDArray[np.int64], max_edge_xy: float,
           max_rounds: int = 16) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Bisect every edge longer than `max_edge_xy` in XY (mm) until none is left.

    Args:
        vertices: (V, 3) mm.
        faces: (F, 3) int64, counter-clockwise seen from outside.
        max_edge_xy: longest allowed XY edge length, mm (math.inf: nothing to do).
        max_rounds: safety bound on bisection rounds (each round at least halves the longest).

    Returns:
        (V', 3) vertices (the originals first, then the midpoints) and (F', 3) faces with the
        parents' orientation.
    """
    if not math.isfinite(max_edge_xy) or len(faces) == 0:
        return vertices, faces
    verts = vertices
    tris = faces
    for _ in range(max_rounds):
        edges, face_edges = unique_edges(tris)
        d = verts[edges[:, 1], :2] - verts[edges[:, 0], :2]
        split = np.hypot(d[:, 0], d[:, 1]) > max_edge_xy
        if not split.any():
            break
        mid_index = np.full(len(edges), -1, dtype=np.int64)
        n_split = int(split.sum())
        mid_index[split] = len(verts) + np.arange(n_split)
        mids = 0.5 * (verts[edges[split, 0]] + verts[edges[split, 1]])
        verts = np.concatenate([verts, mids])
        local = np.concatenate([tris, mid_index[face_edges]], axis=1)  # (F, 6)
        marks = split[face_edges]
        pattern = marks[:, 0] * 1 + marks[:, 1] * 2 + marks[:, 2] * 4
        pieces = []
        for p, templates in _TEMPLATES.items():
            sel = local[pattern == p]
            if len(sel):
                pieces.extend(sel[:, list(t)] for t in templates)
        tris = np.concatenate(pieces)
    return verts, tris
