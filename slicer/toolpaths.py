"""2-D toolpaths of each layer, in XY: perimeters, solid skins and raster infill, in print order.

Each layer becomes one polyline through all its paths (:class:`LayerPaths`): extruding segments
carry their :class:`MoveKind`, the connectors between paths are ``TRAVEL``. Lifting onto the
layer surface, flow and travel planning come later (``lift.py``, ``flow.py``, ``travel.py``).

All geometry work is done with vectorized shapely 2 calls over whole arrays of layers or lines;
there is no per-point Python loop. Units: mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry.base import BaseGeometry

from .toolpath import MoveKind

FloatArray = NDArray[np.float64]
KindArray = NDArray[np.int8]

#: Regions are simplified to within this before offsetting (mm): far below a line width
#: (Cura's meshfix_maximum_deviation is 0.025 mm). Fewer, longer moves on round outlines.
SIMPLIFY_TOL = 0.02
#: Outlines are simplified to within this (mm) to decide where skins go.
MASK_SIMPLIFY_TOL = 0.05


@dataclass(frozen=True)
class LayerPaths:
    """One layer's 2-D toolpath: a polyline through all its paths in print order.

    Attributes:
        k: layer index.
        xy: (P, 2) float64 XY points in mm.
        kind: (P-1,) int8 MoveKind of the segment from xy[i] to xy[i+1]; connectors between
            paths are ``MoveKind.TRAVEL``.
        comb: where a travel may stay on the layer without retracting (the area inside the
            outer wall's centre line), or None.
    """

    k: int
    xy: FloatArray
    kind: KindArray
    comb: BaseGeometry | None = None

    @property
    def empty(self) -> bool:
        """True when the layer has nothing to print."""
        return len(self.xy) < 2


@dataclass(frozen=True)
class PathSettings:
    """What the 2-D stage needs: line width (mm), counts and the infill density (0..1)."""

    line_width: float
    perimeters: int = 2
    infill: float = 0.2
    top_layers: int = 4
    bottom_layers: int = 3
    min_ring_length: float | None = None  # rings shorter than this are dropped (mm); None: 2 w


def interior_masks(regions: Sequence[BaseGeometry], top_layers: int,
                   bottom_layers: int) -> NDArray[np.object_]:
    """Where each layer is interior, i.e. needs no skin: (L,) geometries.

    That is the intersection of the ``top_layers`` regions above and the ``bottom_layers``
    regions below (beyond the first or last layer there is no part, so nothing of the first
    ``bottom_layers`` and last ``top_layers`` layers is interior). With W_m[i] the intersection
    of regions i .. i+m-1 (built up once for every m), up[k] = W_T[k+1], down[k] = W_B[k-B].
    """
    r = np.empty(len(regions), dtype=object)
    r[:] = list(regions)
    n_layers = len(r)
    empty = shapely.Polygon()
    need = max(top_layers, bottom_layers)
    windows: dict[int, NDArray[np.object_]] = {1: r}
    w = r
    for m in range(2, need + 1):
        if len(w) < 2:
            break
        w = shapely.intersection(w[:-1], r[m - 1 :])
        windows[m] = w
    up = r.copy()  # T = 0: no top skin, "the part above" is everything in this layer
    down = r.copy()
    if top_layers > 0:
        up = np.full(n_layers, empty, dtype=object)
        if n_layers > top_layers:
            up[: n_layers - top_layers] = windows[top_layers][1:]
    if bottom_layers > 0:
        down = np.full(n_layers, empty, dtype=object)
        if n_layers > bottom_layers:
            down[bottom_layers:] = windows[bottom_layers][: n_layers - bottom_layers]
    if top_layers == 0:
        return down
    if bottom_layers == 0:
        return up
    return np.asarray(shapely.intersection(up, down), dtype=np.object_)


def solid_masks(regions: Sequence[BaseGeometry], top_layers: int,
                bottom_layers: int) -> NDArray[np.object_]:
    """Where each layer must be solid: (L,) geometries.

    Layer k is solid where the part ends within ``top_layers`` layers above it or
    ``bottom_layers`` layers below it: region_k minus :func:`interior_masks`.
    """
    r = np.empty(len(regions), dtype=object)
    r[:] = list(regions)
    interior = interior_masks(list(r), top_layers, bottom_layers)
    return np.asarray(shapely.difference(r, interior), dtype=np.object_)


def _scanline_crossings(area: BaseGeometry, pos: FloatArray,
                        across: int) -> tuple[NDArray[np.int64], FloatArray] | None:
    """Where the scanlines u = pos[j] (u = coordinate ``across``) cross the rings of ``area``.

    Returns (line index j, along-coordinate v) of every crossing sorted by (j, v), or None when
    some line has an odd number of crossings (a degenerate ring). Each edge counts the lines
    in [min(u0, u1), max(u0, u1)), so a vertex on a line is counted once.
    """
    polys = shapely.get_parts(area)
    polys = polys[shapely.get_type_id(polys) == 3]
    if len(polys) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    coords, idx = shapely.get_coordinates(shapely.get_rings(polys), return_index=True)
    same = idx[1:] == idx[:-1]
    a = coords[:-1][same]
    b = coords[1:][same]
    along = 1 - across
    u0, u1 = a[:, across], b[:, across]
    lo = np.minimum(u0, u1)
    hi = np.maximum(u0, u1)
    j0 = np.searchsorted(pos, lo, side="left")
    j1 = np.searchsorted(pos, hi, side="left")
    count = j1 - j0
    edge = np.repeat(np.arange(len(a)), count)
    j = j0[edge] + (np.arange(len(edge)) - np.repeat(np.cumsum(count) - count, count))
    du = (u1 - u0)[edge]
    v = a[edge, along] + (pos[j] - u0[edge]) * (b[edge, along] - a[edge, along]) / du
    order = np.lexsort((v, j))
    j, v = j[order], v[order]
    if len(j) % 2 or np.any(j[0::2] != j[1::2]):
        return None
    return j, v


def raster_segments(area: BaseGeometry, spacing: float, vertical: bool) -> FloatArray:
    """Straight raster lines of ``area`` at ``spacing`` (mm) on a global grid, in print order.

    Lines run along x (``vertical`` False) or y, at positions (i + 1/2) * spacing across them,
    so sparse infill stacks from layer to layer. Returns (M, 2, 2) segments (start, end),
    ordered by scanline with alternating direction (boustrophedon). The crossings of all ring
    edges with all scanlines are computed at once with numpy (even-odd pairing).
    """
    if area.is_empty or spacing <= 0:
        return np.zeros((0, 2, 2))
    x0, y0, x1, y1 = area.bounds
    lo, hi = (x0, x1) if vertical else (y0, y1)
    first = np.floor(lo / spacing - 0.5)
    pos = (np.arange(first, np.ceil(hi / spacing) + 1.0) + 0.5) * spacing
    pos = pos[(pos > lo) & (pos < hi)]
    if len(pos) == 0:
        return np.zeros((0, 2, 2))
    along, across = (1, 0) if vertical else (0, 1)
    found = _scanline_crossings(area, pos, across)
    if found is None:
        return _raster_segments_shapely(area, pos, vertical)
    j, v = found
    line = j[0::2]
    va, vb = v[0::2], v[1::2]
    keep = vb - va > 1e-6
    line, va, vb = line[keep], va[keep], vb[keep]
    odd = (line - (line.min() if len(line) else 0)) % 2 == 1
    seg = np.empty((len(line), 2, 2))
    seg[:, :, across] = pos[line][:, None]
    seg[:, 0, along] = np.where(odd, vb, va)
    seg[:, 1, along] = np.where(odd, va, vb)
    order = np.lexsort((np.where(odd, -va, va), line))
    return np.asarray(seg[order], dtype=float)


def _raster_segments_shapely(area: BaseGeometry, pos: FloatArray, vertical: bool) -> FloatArray:
    """The same as :func:`raster_segments` by shapely intersection (for degenerate rings)."""
    x0, y0, x1, y1 = area.bounds
    a0, a1 = (y0 - 1.0, y1 + 1.0) if vertical else (x0 - 1.0, x1 + 1.0)
    n = len(pos)
    coords = np.empty((n, 2, 2))
    if vertical:
        coords[:, :, 0] = pos[:, None]
        coords[:, 0, 1], coords[:, 1, 1] = a0, a1
    else:
        coords[:, :, 1] = pos[:, None]
        coords[:, 0, 0], coords[:, 1, 0] = a0, a1
    lines = shapely.multilinestrings(shapely.linestrings(coords))
    parts = shapely.get_parts(shapely.intersection(lines, area))
    # LineStrings only (drop points where a line touches a corner, and empty parts)
    parts = parts[(shapely.get_type_id(parts) == 1) & ~shapely.is_empty(parts)]
    if len(parts) == 0:
        return np.zeros((0, 2, 2))
    pts, idx = shapely.get_coordinates(parts, return_index=True)
    starts = np.searchsorted(idx, np.arange(len(parts)))
    ends = np.append(starts[1:], len(idx)) - 1
    seg = np.stack([pts[starts], pts[ends]], axis=1)
    along, across = (1, 0) if vertical else (0, 1)
    flip = seg[:, 0, along] > seg[:, 1, along]
    seg[flip] = seg[flip, ::-1]
    spacing = pos[1] - pos[0] if n > 1 else 1.0
    line_no = np.round((seg[:, 0, across] - pos[0]) / spacing).astype(np.int64)
    odd = line_no % 2 == 1
    key = np.where(odd, -seg[:, 0, along], seg[:, 0, along])
    order = np.lexsort((key, line_no))
    seg = seg[order]
    odd = odd[order]
    seg[odd] = seg[odd, ::-1]
    keep = np.hypot(*(seg[:, 1] - seg[:, 0]).T) > 1e-6
    return np.asarray(seg[keep], dtype=float)


def _rings(geom: BaseGeometry, min_len: float) -> NDArray[np.object_]:
    """All rings (exteriors and holes) of ``geom`` at least ``min_len`` long (mm)."""
    if geom.is_empty:
        return np.zeros(0, dtype=object)
    polys = shapely.get_parts(geom)
    polys = polys[shapely.get_type_id(polys) == 3]
    rings = shapely.get_rings(polys)
    rings = rings[~shapely.is_missing(rings)]
    return np.asarray(rings[shapely.length(rings) >= min_len], dtype=object)


def _rings_block(rings: NDArray[np.object_], kind: MoveKind) -> tuple[FloatArray, KindArray]:
    """Rings as one polyline with travel connectors between them."""
    if len(rings) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int8)
    pts, idx = shapely.get_coordinates(rings, return_index=True)
    kinds = np.where(idx[1:] == idx[:-1], np.int8(kind), np.int8(MoveKind.TRAVEL))
    return pts, kinds.astype(np.int8)


def _segments_block(seg: FloatArray, kind: MoveKind) -> tuple[FloatArray, KindArray]:
    """(M, 2, 2) segments as one polyline: extrude, travel, extrude, ..."""
    if len(seg) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int8)
    pts = seg.reshape(-1, 2)
    kinds = np.full(len(pts) - 1, np.int8(MoveKind.TRAVEL), dtype=np.int8)
    kinds[0::2] = np.int8(kind)
    return pts, kinds


def _join(blocks: list[tuple[FloatArray, KindArray]]) -> tuple[FloatArray, KindArray]:
    """Concatenate polylines with a travel connector between consecutive non-empty blocks."""
    blocks = [b for b in blocks if len(b[0])]
    if not blocks:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int8)
    pts = np.concatenate([b[0] for b in blocks])
    parts: list[KindArray] = []
    for i, (_, kinds) in enumerate(blocks):
        if i:
            parts.append(np.array([MoveKind.TRAVEL], dtype=np.int8))
        parts.append(kinds)
    return pts, np.concatenate(parts).astype(np.int8)


def _island_of(islands: NDArray[np.object_], points: NDArray[np.object_]) -> NDArray[np.int64]:
    """Index of the island (polygon) each point lies in or nearest to: (M,)."""
    if len(islands) <= 1 or len(points) == 0:
        return np.zeros(len(points), dtype=np.int64)
    dist = shapely.distance(points[:, None], islands[None, :])
    return np.asarray(np.argmin(dist, axis=1), dtype=np.int64)


def _island_order(islands: NDArray[np.object_]) -> list[int]:
    """Islands in print order: the first, then always the nearest one not yet printed."""
    n = len(islands)
    if n <= 1:
        return [0]
    centre = shapely.get_coordinates(shapely.point_on_surface(islands))
    order = [0]
    left = set(range(1, n))
    while left:
        rest = np.fromiter(left, dtype=np.int64)
        d = np.hypot(*(centre[rest] - centre[order[-1]]).T)
        nxt = int(rest[np.argmin(d)])
        order.append(nxt)
        left.remove(nxt)
    return order


def plan_layers(regions: Sequence[BaseGeometry], settings: PathSettings) -> list[LayerPaths]:
    """The 2-D toolpath of every layer from its region (shapely (Multi)Polygon in XY, mm).

    Per layer and island (nearest island next): inner walls (innermost first), the outer wall,
    then solid skin where the layer is within ``top_layers``/``bottom_layers`` of the part's top
    or bottom, then sparse raster infill at ``infill`` density; rasters alternate 0/90 degrees
    between layers. At ``infill`` >= 1 the whole interior is solid (SKIN where a skin is due,
    FILL elsewhere).
    """
    w = settings.line_width
    n_layers = len(regions)
    if n_layers == 0:
        return []
    r = np.empty(n_layers, dtype=object)
    r[:] = list(regions)
    # Drop near-collinear vertices (sections of a refined mesh have many): GEOS set operations
    # on nearly coincident boundaries of consecutive layers are otherwise very slow.
    simple = shapely.simplify(r, SIMPLIFY_TOL, preserve_topology=False)
    bad = ~shapely.is_valid(simple)
    if bad.any():
        simple[bad] = shapely.simplify(r[bad], SIMPLIFY_TOL)
    r = simple
    min_len = settings.min_ring_length if settings.min_ring_length is not None else 2.0 * w
    walls = [shapely.buffer(r, -(i + 0.5) * w, join_style="mitre", mitre_limit=2.0)
             for i in range(settings.perimeters)]
    inner = shapely.buffer(r, -settings.perimeters * w, join_style="mitre", mitre_limit=2.0) \
        if settings.perimeters > 0 else r
    # The skin boundary need not be exact: work out where skins go on coarser outlines.
    coarse = shapely.simplify(r, MASK_SIMPLIFY_TOL, preserve_topology=False)
    bad = ~shapely.is_valid(coarse)
    coarse[bad] = r[bad]
    interior = interior_masks(list(coarse), settings.top_layers, settings.bottom_layers)
    skin_area = shapely.difference(inner, interior)
    fill_area = shapely.intersection(inner, interior)
    density = min(max(settings.infill, 0.0), 1.0)
    out: list[LayerPaths] = []
    for k in range(n_layers):
        vertical = k % 2 == 1
        rings = [_rings(walls[i][k], min_len) for i in range(settings.perimeters)]
        skin = raster_segments(skin_area[k], w, vertical)
        fill = (raster_segments(fill_area[k], w / density, vertical) if density > 0
                else np.zeros((0, 2, 2)))
        islands = shapely.get_parts(r[k])
        islands = islands[shapely.get_type_id(islands) == 3]
        ring_island = [_island_of(islands, shapely.get_point(rg, 0)) for rg in rings]
        skin_island = _island_of(islands, shapely.points(skin.mean(axis=1)))
        fill_island = _island_of(islands, shapely.points(fill.mean(axis=1)))
        blocks: list[tuple[FloatArray, KindArray]] = []
        for isl in _island_order(islands):
            for i in range(settings.perimeters - 1, -1, -1):
                kind = MoveKind.WALL_OUTER if i == 0 else MoveKind.WALL_INNER
                blocks.append(_rings_block(rings[i][ring_island[i] == isl], kind))
            blocks.append(_segments_block(skin[skin_island == isl], MoveKind.SKIN))
            blocks.append(_segments_block(fill[fill_island == isl], MoveKind.FILL))
        xy, kind_arr = _join(blocks)
        comb = walls[0][k] if settings.perimeters > 0 else r[k]
        out.append(LayerPaths(k, xy, kind_arr, comb))
    return out
