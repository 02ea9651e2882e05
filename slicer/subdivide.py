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


class TooManyFacets(ValueError):
    """Refinement would exceed its facet budget (the surface is too curved for the part)."""


def _measure(d: NDArray[np.float64], metric: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """Squared XY length of edge vectors d (..., 2) in `metric` (2, 2): |d^T M d|; plain
    squared length when metric is None."""
    if metric is None:
        return np.asarray(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.abs(metric[0, 0] * d[..., 0] ** 2 + 2 * metric[0, 1] * d[..., 0] * d[..., 1]
                  + metric[1, 1] * d[..., 1] ** 2)


def refine(vertices: NDArray[np.float64], faces: NDArray[np.int64], max_edge_xy: float,
           max_rounds: int = 24, max_faces: int = 12_000_000,
           metric: NDArray[np.float64] | None = None,
           ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Bisect every edge longer than `max_edge_xy` in XY (mm) until none is left.

    With a `metric` M (2, 2) the length of an edge d is sqrt(|d^T M d|) instead: for a surface
    of Hessian H and bound K, M = H / K splits only where the surface bends along the edge
    (a cylindrical surface needs no splits along its axis), with the same error bound, since
    the interpolation error on a facet is (1/2) sum lambda_i lambda_j d_ij^T H d_ij.

    A facet whose three edges are short enough is final: it is never touched again (a facet
    only splits an edge that is too long, and both facets of that edge see it so). Each round
    therefore only works on the facets still too large.

    Args:
        vertices: (V, 3) mm.
        faces: (F, 3) int64, counter-clockwise seen from outside.
        max_edge_xy: longest allowed XY edge length, mm (math.inf: nothing to do).
        max_rounds: safety bound on bisection rounds.
        max_faces: facet budget; TooManyFacets is raised before it is exceeded.

    Returns:
        (V', 3) vertices (the originals first, then the midpoints) and (F', 3) faces with the
        parents' orientation.
    """
    if not math.isfinite(max_edge_xy) or len(faces) == 0:
        return vertices, faces
    limit = max_edge_xy * max_edge_xy
    # a facet with longest XY edge L ends as at least about (L / max_edge)^2 pieces
    corner = vertices[faces][:, :, :2]
    longest2 = _measure(np.roll(corner, -1, axis=1) - corner, metric).max(axis=1)
    if float((longest2 / limit).sum()) > max_faces:
        raise TooManyFacets(f"refinement needs more than {max_faces:,} facets")
    chunks_v = [vertices]
    n_verts = len(vertices)
    verts = vertices
    tris = faces
    final: list[NDArray[np.int64]] = []
    for _ in range(max_rounds):
        corner = verts[tris][:, :, :2]  # (F, 3, 2)
        d = np.roll(corner, -1, axis=1) - corner  # edge i: corner i -> i+1
        long = _measure(d, metric) > limit
        active = long.any(axis=1)
        final.append(tris[~active])
        tris, long = tris[active], long[active]
        if len(tris) == 0:
            break
        a = tris[long]
        b = np.roll(tris, -1, axis=1)[long]
        lo = np.minimum(a, b)
        hi = np.maximum(a, b)
        ukey, inv = np.unique(lo * n_verts + hi, return_inverse=True)
        ulo = ukey // n_verts
        uhi = ukey % n_verts
        mids = 0.5 * (verts[ulo] + verts[uhi])
        mid_index = np.full(tris.shape, -1, dtype=np.int64)
        mid_index[long] = n_verts + inv.ravel()
        chunks_v.append(mids)
        n_verts += len(mids)
        verts = np.concatenate(chunks_v) if len(chunks_v) > 1 else chunks_v[0]
        chunks_v = [verts]
        local = np.concatenate([tris, mid_index], axis=1)  # (F, 6): a, b, c, mab, mbc, mca
        pattern = long[:, 0] * 1 + long[:, 1] * 2 + long[:, 2] * 4
        pieces: list[NDArray[np.int64]] = []
        for p, templates in _TEMPLATES.items():
            sel = local[pattern == p]
            if len(sel):
                pieces.extend(sel[:, list(t)] for t in templates)
        tris = np.concatenate(pieces)
        if len(tris) + sum(len(f) for f in final) > max_faces:
            raise TooManyFacets(f"refinement needs more than {max_faces:,} facets")
    final.append(tris)
    return verts, np.concatenate(final)
