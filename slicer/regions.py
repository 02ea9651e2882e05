"""Polygons with holes from the closed section loops of each layer (shapely 2).

Nesting is even-odd: a loop inside an even number of other loops of its layer is an outer
boundary, inside an odd number a hole of the loop that immediately contains it. This does not
trust the facets' orientation, so a mesh with flipped normals still gives the right regions.
Coordinates are XY in mm. Output polygons run counter-clockwise outside, clockwise around holes.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from .intersect import Rings

#: Loops enclosing less than this area (mm^2) are dropped (slivers from grazing cuts).
MIN_LOOP_AREA = 1e-6


def _as_multipolygon(geom: shapely.Geometry) -> MultiPolygon:
    """Any polygonal result as a MultiPolygon (other parts dropped)."""
    if isinstance(geom, MultiPolygon):
        return geom
    if isinstance(geom, Polygon):
        return MultiPolygon([geom]) if not geom.is_empty else MultiPolygon()
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty]
    out: list[Polygon] = []
    for g in polys:
        out.extend(_as_multipolygon(g).geoms)
    return MultiPolygon(out)


def _nest(polys: NDArray[np.object_], areas: NDArray[np.float64]) -> MultiPolygon:
    """Even-odd nesting of one layer's loop polygons (each a simple shell) into a region."""
    n = len(polys)
    if n == 1:
        return MultiPolygon([orient(p, 1.0) for p in _as_multipolygon(polys[0]).geoms])
    # a loop's first vertex is strictly inside or outside every other loop of a valid section
    probes = shapely.get_point(shapely.get_exterior_ring(polys), 0)
    if n <= 16:
        inside = shapely.within(probes[:, None], polys[None, :])
        np.fill_diagonal(inside, False)
        inner, outer = np.nonzero(inside)
    else:
        inner, outer = shapely.STRtree(polys).query(probes, predicate="within")
        sel = inner != outer
        inner, outer = inner[sel], outer[sel]
    depth = np.bincount(inner, minlength=n)
    # the parent of a loop: the smallest loop containing it
    parent = np.full(n, -1, dtype=np.int64)
    if len(inner):
        order = np.lexsort((areas[outer], inner))  # per inner, smallest container first
        first = np.unique(inner[order], return_index=True)[1]
        parent[inner[order][first]] = outer[order][first]
    shells = np.flatnonzero(depth % 2 == 0)
    holes: dict[int, list[int]] = {int(s): [] for s in shells}
    for h in np.flatnonzero(depth % 2 == 1):
        holes.setdefault(int(parent[h]), []).append(int(h))
    out: list[Polygon] = []
    for s in shells:
        shell = polys[s].exterior
        hole_rings = [polys[h].exterior for h in holes[int(s)]]
        poly = Polygon(shell, hole_rings)
        if hole_rings and not poly.is_valid:  # a hole touching its shell, say
            out.extend(_as_multipolygon(shapely.make_valid(poly)).geoms)
        else:
            out.append(poly)
    if len(out) > 1:
        # shells of a valid section are disjoint; touching solids (two bodies sharing a face)
        # give shells that touch or overlap: merge those
        shells_arr = np.array(out, dtype=object)
        box = shapely.bounds(shells_arr)  # (n, 4): candidates are pairs whose boxes overlap
        lo, hi = box[:, :2], box[:, 2:]
        overlap = ((lo[:, None, :] <= hi[None, :, :]) & (lo[None, :, :] <= hi[:, None, :]))
        a, b = np.nonzero(overlap.all(axis=2))
        pair = a < b
        if pair.any() and shapely.intersects(shells_arr[a[pair]], shells_arr[b[pair]]).any():
            return MultiPolygon([orient(p, 1.0)
                                 for p in _as_multipolygon(shapely.unary_union(out)).geoms])
    return MultiPolygon([orient(p, 1.0) for p in out])


def build_regions(rings: Rings, n_layers: int) -> list[MultiPolygon]:
    """The region of each plane from its closed loops.

    Args:
        rings: chained loops (only closed ones are used); XY of their points.
        n_layers: number of planes L.

    Returns:
        L MultiPolygons in XY (mm); empty where a plane meets nothing.
    """
    regions = [MultiPolygon() for _ in range(n_layers)]
    sizes = np.diff(rings.starts)
    use = rings.closed & (sizes >= 3)
    if not use.any():
        return regions
    idx = np.flatnonzero(use)
    # vectorized construction of all loops at once
    ring_id = np.repeat(np.arange(len(idx)), sizes[idx])
    xy = rings.points[np.repeat(use, sizes), :2]
    loops = shapely.linearrings(xy, indices=ring_id)
    polys = shapely.polygons(loops)
    valid = shapely.is_valid(polys)
    if not valid.all():
        fixed = shapely.make_valid(polys[~valid])
        # a self-touching loop: keep its polygonal area (even-odd nesting still applies)
        polys[~valid] = [shapely.union_all(_as_multipolygon(g).geoms) if not g.is_empty else g
                         for g in fixed]
    areas = shapely.area(polys)
    keep = areas > MIN_LOOP_AREA
    plane = rings.plane[idx][keep]
    polys = polys[keep]
    areas = areas[keep]
    order = np.argsort(plane, kind="stable")
    plane, polys, areas = plane[order], polys[order], areas[order]
    cuts = np.flatnonzero(np.diff(plane)) + 1
    for group in np.split(np.arange(len(plane)), cuts):
        if len(group) == 0:
            continue
        k = int(plane[group[0]])
        layer_polys = polys[group]
        if any(not isinstance(g, Polygon) for g in layer_polys):
            # repaired loops may be multi-part: flatten to simple polygons first
            flat = [q for g in layer_polys for q in _as_multipolygon(g).geoms]
            layer_polys = np.array(flat, dtype=object)
            areas_k = shapely.area(layer_polys)
        else:
            areas_k = areas[group]
        regions[k] = _nest(layer_polys, areas_k)
    return regions
