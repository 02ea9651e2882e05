"""Intersection of a mesh with the offset copies z = S(x, y) + p_j of a slicing surface.

Method (DESIGN.md, "Intersections"): the mesh is refined until S is flat over every facet
(:mod:`.subdivide`), sheared (w = z - S at the vertices) and cut by the planes w = p_j,
vectorized over all (facet, plane) pairs at once. A vertex counts as above a plane when
w >= p (half-open), so a vertex exactly on a plane, or a facet lying in one, never gives a
doubled or dangling segment: every facet the plane separates has exactly one edge going down and
one going up. A crossing point is named by (mesh edge, plane), so the segments of a closed mesh
chain into closed loops without comparing floats. Each point is then moved along its edge onto
the true surface (safeguarded Newton on z(t) - S(x(t), y(t)) - p), so it lies on the facet and
on the surface to rounding error.

Loops run counter-clockwise around material seen from above (outer boundaries CCW, holes CW)
when the facets are oriented outwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .surfaces import Quadratic, Surface

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Rings:
    """The chained intersection loops of all planes.

    Attributes:
        points: (N, 3) float64, mm: points on the part's surface with z = S(x, y) + p_j.
        starts: (R + 1,) int64: ring r is points[starts[r]:starts[r + 1]] (first point not
            repeated at the end).
        plane: (R,) int64 plane index j of each ring.
        closed: (R,) bool: False for a chain of an open mesh that could not be closed.
        warnings: what went wrong (open chains closed or dropped), one sentence each.
    """

    points: FloatArray
    starts: IntArray
    plane: IntArray
    closed: NDArray[np.bool_]
    warnings: list[str] = field(default_factory=list)

    @property
    def count(self) -> int:
        """Number of rings R."""
        return len(self.plane)

    def ring(self, r: int) -> FloatArray:
        """(n, 3) points of ring r."""
        return self.points[self.starts[r]:self.starts[r + 1]]


def _pairs(lo: FloatArray, hi: FloatArray, planes: FloatArray) -> tuple[IntArray, IntArray]:
    """All (facet, plane) pairs with lo < p <= hi (planes sorted ascending)."""
    j0 = np.searchsorted(planes, lo, side="right")
    j1 = np.searchsorted(planes, hi, side="right")
    n = np.maximum(j1 - j0, 0)
    total = int(n.sum())
    facet = np.repeat(np.arange(len(lo), dtype=np.int64), n)
    first = np.cumsum(n) - n
    plane = np.repeat(j0, n) + (np.arange(total, dtype=np.int64) - np.repeat(first, n))
    return facet, plane.astype(np.int64)


def _edge_points(vertices: FloatArray, w: FloatArray, edges: IntArray, p: FloatArray,
                 surface: Surface | None, iterations: int = 40,
                 residual: float = 1e-10) -> FloatArray:
    """Where each edge meets its plane: (n, 3) points.

    Edge i runs from vertex edges[i, 0] to edges[i, 1] (n, 2); w is z - S at the vertices.
    The linear root of the sheared edge starts a safeguarded Newton iteration on the true function
    g(t) = z(t) - S(x(t), y(t)) - p, bracketed by the sign change at the edge's ends, until
    |g| <= `residual` mm everywhere (or `iterations` steps).
    """
    a = edges[:, 0]
    b = edges[:, 1]
    wa = w[a]
    wb = w[b]
    dw = wb - wa
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dw != 0.0, (p - wa) / dw, 0.0)
    t = np.clip(t, 0.0, 1.0)
    va = vertices[a]
    d = vertices[b] - va
    if isinstance(surface, Quadratic) and len(t):
        return va + _quadratic_root(va, d, p, surface, t)[:, None] * d
    if surface is not None and len(t):
        ga = wa - p  # g(0)
        lo = np.zeros_like(t)
        hi = np.ones_like(t)
        rising = ga < 0.0  # g(0) < 0 <= g(1), else g(0) >= 0 > g(1)
        for _ in range(iterations):
            x = va[:, 0] + t * d[:, 0]
            y = va[:, 1] + t * d[:, 1]
            g = va[:, 2] + t * d[:, 2] - surface.height(x, y) - p
            if float(np.abs(g).max()) <= residual:
                break
            gx, gy = surface.gradient(x, y)
            dg = d[:, 2] - gx * d[:, 0] - gy * d[:, 1]
            below = (g < 0.0) == rising
            lo = np.where(below, t, lo)
            hi = np.where(below, hi, t)
            with np.errstate(divide="ignore", invalid="ignore"):
                tn = t - g / dg
            bad = ~np.isfinite(tn) | (tn < lo) | (tn > hi)
            done = np.abs(g) <= residual
            t = np.where(done, t, np.where(bad, 0.5 * (lo + hi), tn))
    return va + t[:, None] * d


def _quadratic_root(va: FloatArray, d: FloatArray, p: FloatArray, s: Quadratic,
                    t_lin: FloatArray) -> FloatArray:
    """The root in [0, 1] of S(v(t)) + p - z(t) = J t^2 + K t + L along v(t) = va + t d.

    With u = va - (x0, y0): J = A dx^2 + B dy^2, K = 2 A dx ux + 2 B dy uy - dz,
    L = A ux^2 + B uy^2 + p - va_z (DESIGN.md's corrected eq. 3). The ends of the edge lie on
    opposite sides, so exactly one root lies in [0, 1]; both roots are formed stably and the
    one in range taken (the linear estimate `t_lin` where the quadratic is degenerate).
    """
    ux = va[:, 0] - s.x0
    uy = va[:, 1] - s.y0
    dx, dy = d[:, 0], d[:, 1]
    J = s.A * dx * dx + s.B * dy * dy
    K = 2.0 * (s.A * dx * ux + s.B * dy * uy) - d[:, 2]
    L = s.A * ux * ux + s.B * uy * uy + p - va[:, 2]
    disc = np.maximum(K * K - 4.0 * J * L, 0.0)
    q = -0.5 * (K + np.copysign(np.sqrt(disc), K))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = q / J
        t2 = L / q
    eps = 1e-9
    ok1 = np.isfinite(t1) & (t1 >= -eps) & (t1 <= 1 + eps)
    ok2 = np.isfinite(t2) & (t2 >= -eps) & (t2 <= 1 + eps)
    # of two roots in range (a grazing edge) take the one nearer the linear estimate
    pick2 = ok2 & (~ok1 | (np.abs(t2 - t_lin) < np.abs(t1 - t_lin)))
    t = np.where(pick2, t2, np.where(ok1, t1, t_lin))
    return np.clip(t, 0.0, 1.0)


def _chain(start_key: IntArray, end_key: IntArray) -> IntArray:
    """Successor of each segment: the segment that starts where it ends (-1: none).

    Made injective, so the segments form disjoint paths and cycles even on a non-manifold mesh.
    """
    order = np.argsort(start_key, kind="stable")
    sk = start_key[order]
    pos = np.searchsorted(sk, end_key)
    pos_c = np.minimum(pos, len(sk) - 1)
    found = (pos < len(sk)) & (sk[pos_c] == end_key)
    nxt = np.where(found, order[pos_c], -1)
    # at most one predecessor per segment
    has = np.flatnonzero(nxt >= 0)
    _, first = np.unique(nxt[has], return_index=True)
    keep = np.zeros(len(nxt), dtype=bool)
    keep[has[first]] = True
    nxt[~keep] = -1
    return nxt


def _order_paths(nxt: IntArray) -> tuple[IntArray, IntArray, NDArray[np.bool_]]:
    """Split an injective successor map into its paths and cycles.

    Returns:
        order: (S,) segments, grouped by chain, each chain from its head in successor order.
        bounds: (C + 1,) offsets of the chains in `order`.
        closed: (C,) whether each chain is a cycle.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(nxt)
    src = np.flatnonzero(nxt >= 0)
    graph = coo_matrix((np.ones(len(src)), (src, nxt[src])), shape=(n, n))
    n_comp, label = connected_components(graph, directed=True, connection="weak")
    has_pred = np.zeros(n, dtype=bool)
    has_pred[nxt[src]] = True
    # the head of each chain: the segment without predecessor, or for a cycle its lowest index
    head = np.full(n_comp, n, dtype=np.int64)
    np.minimum.at(head, label[~has_pred], np.flatnonzero(~has_pred))
    closed = head == n
    lowest = np.full(n_comp, n, dtype=np.int64)
    np.minimum.at(lowest, label, np.arange(n, dtype=np.int64))
    head = np.where(closed, lowest, head)
    # cut every cycle just before its head
    cut = nxt.copy()
    is_head = np.zeros(n, dtype=bool)
    is_head[head] = True
    cut[(cut >= 0) & is_head[np.maximum(cut, 0)]] = -1
    # list ranking by pointer doubling: distance to the chain's tail
    dist = (cut >= 0).astype(np.int64)
    ptr = cut.copy()
    while (ptr >= 0).any():
        live = ptr >= 0
        idx = np.flatnonzero(live)
        dist[idx] += dist[ptr[idx]]
        ptr[idx] = ptr[ptr[idx]]
    counts = np.bincount(label, minlength=n_comp)
    bounds = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    # place each segment directly: its chain's offset plus its distance from the head
    position = bounds[label] + counts[label] - 1 - dist
    order = np.empty(n, dtype=np.int64)
    order[position] = np.arange(n, dtype=np.int64)
    return order, bounds, closed


def intersect(vertices: FloatArray, faces: IntArray, surface: Surface | None,
              planes: FloatArray, gap_tol: float = 1.0,
              sheared: FloatArray | None = None) -> Rings:
    """Cut a (refined) mesh by the surfaces z = S(x, y) + p_j and chain the loops.

    Args:
        vertices: (V, 3) mm, refined so that S is flat over each facet within tolerance.
        faces: (F, 3) int64, oriented outwards.
        surface: the slicing surface; None for planar (S = 0).
        planes: (L,) ascending offsets p_j (mm).
        gap_tol: open chains whose ends lie within this distance (mm) are closed; longer open
            chains are dropped with a warning.
        sheared: (V,) z - S at the vertices when already known (mm).
    """
    planes = np.asarray(planes, dtype=np.float64)
    if sheared is not None:
        w = np.asarray(sheared, dtype=np.float64)
    elif surface is None:
        w = vertices[:, 2].copy()
    else:
        w = vertices[:, 2] - surface.height(vertices[:, 0], vertices[:, 1])
    empty = Rings(np.zeros((0, 3)), np.zeros(1, dtype=np.int64), np.zeros(0, dtype=np.int64),
                  np.zeros(0, dtype=bool))
    if len(faces) == 0 or len(planes) == 0:
        return empty
    fw = w[faces]
    facet, plane = _pairs(fw.min(axis=1), fw.max(axis=1), planes)
    if len(facet) == 0:
        return empty
    p = planes[plane]
    below = fw[facet] < p[:, None]  # (S, 3) half-open: on the plane counts as above
    below_next = np.roll(below, -1, axis=1)  # corner i+1 of edge i
    down = ~below & below_next  # edge i goes from above to below: the segment starts there
    up = below & ~below_next
    corners = faces[facet]
    rows = np.arange(len(facet))
    i_start = np.argmax(down, axis=1)
    i_end = np.argmax(up, axis=1)
    nxt_corner = (np.arange(3) + 1) % 3
    sa, sb = corners[rows, i_start], corners[rows, nxt_corner[i_start]]
    ea, eb = corners[rows, i_end], corners[rows, nxt_corner[i_end]]
    # an edge is named by its vertices, smaller first, so both its facets agree exactly
    edges = np.stack([np.minimum(sa, sb), np.maximum(sa, sb)], axis=1)
    end_edges = np.stack([np.minimum(ea, eb), np.maximum(ea, eb)], axis=1)
    n_v = len(vertices)
    n_planes = len(planes)
    start_key = edges[:, 0] * n_v + edges[:, 1]
    end_key = end_edges[:, 0] * n_v + end_edges[:, 1]
    if n_v * n_v * n_planes < 2**62:
        start_key = start_key * n_planes + plane
        end_key = end_key * n_planes + plane
    else:  # renumber the edges in use so that (edge, plane) fits one int64
        both, inv = np.unique(np.concatenate([start_key, end_key]), return_inverse=True)
        start_key = inv[:len(facet)] * n_planes + plane
        end_key = inv[len(facet):] * n_planes + plane
        del both

    nxt = _chain(start_key, end_key)
    order, bounds, closed = _order_paths(nxt)
    start_pts = _edge_points(vertices, w, edges[order], p[order], surface)
    ring_plane = plane[order[bounds[:-1]]]

    warnings: list[str] = []
    if closed.all():
        return Rings(start_pts, bounds, ring_plane, closed, warnings)

    # Open chains (open meshes): append each chain's last end point, then close what nearly
    # closes and drop the rest.
    tails = order[bounds[1:] - 1]
    open_ids = np.flatnonzero(~closed)
    tail_pts = _edge_points(vertices, w, end_edges[tails[open_ids]], p[tails[open_ids]], surface)
    pieces: list[FloatArray] = []
    starts = [0]
    planes_out: list[int] = []
    closed_out: list[bool] = []
    n_dropped = 0
    n_closed = 0
    tail_of = dict(zip(open_ids.tolist(), tail_pts, strict=True))
    joined = _join_open(open_ids, start_pts, bounds, tail_of, ring_plane, gap_tol)
    for c in np.flatnonzero(closed):
        pieces.append(start_pts[bounds[c]:bounds[c + 1]])
        starts.append(starts[-1] + int(bounds[c + 1] - bounds[c]))
        planes_out.append(int(ring_plane[c]))
        closed_out.append(True)
    for chain_ids, is_closed in joined:
        pts = np.concatenate(
            [np.vstack([start_pts[bounds[c]:bounds[c + 1]], tail_of[c][None]]) for c in chain_ids])
        if not is_closed:
            n_dropped += 1
            continue
        n_closed += 1
        pieces.append(pts)
        starts.append(starts[-1] + len(pts))
        planes_out.append(int(ring_plane[chain_ids[0]]))
        closed_out.append(True)
    if n_closed:
        warnings.append(f"closed {n_closed} open section loops (the mesh has holes)")
    if n_dropped:
        warnings.append(f"dropped {n_dropped} open section chains that do not close "
                        "(the mesh has holes or loose surfaces)")
    points = np.concatenate(pieces) if pieces else np.zeros((0, 3))
    return Rings(points, np.asarray(starts, dtype=np.int64),
                 np.asarray(planes_out, dtype=np.int64), np.asarray(closed_out, dtype=bool),
                 warnings)


def _join_open(open_ids: IntArray, start_pts: FloatArray, bounds: IntArray,
               tail_of: dict[int, FloatArray], ring_plane: IntArray,
               gap_tol: float) -> list[tuple[list[int], bool]]:
    """Greedily join open chains of one plane end to start across gaps below `gap_tol` (mm).

    Returns groups of chain ids in joining order and whether each group closes. Open chains are
    rare (holes in a mesh); a k-d tree of the chain heads of each plane keeps a badly broken
    mesh with many of them cheap.
    """
    from scipy.spatial import cKDTree

    groups: list[tuple[list[int], bool]] = []
    by_plane: dict[int, list[int]] = {}
    for c in open_ids.tolist():
        by_plane.setdefault(int(ring_plane[c]), []).append(c)
    for chains in by_plane.values():
        heads = np.array([start_pts[bounds[c]][:2] for c in chains])
        tree = cKDTree(heads)
        used = np.zeros(len(chains), dtype=bool)
        for i in range(len(chains)):
            if used[i]:
                continue
            used[i] = True
            group = [i]
            closed = False
            while True:
                end = tail_of[chains[group[-1]]][:2]
                if np.hypot(*(end - heads[i])) <= gap_tol:
                    closed = True
                    break
                near = tree.query_ball_point(end, gap_tol)
                free = [j for j in near if not used[j]]
                if not free:
                    break
                j = min(free, key=lambda j: float(np.hypot(*(heads[j] - end))))
                used[j] = True
                group.append(j)
            groups.append(([chains[g] for g in group], closed))
    return groups
