"""Layers of a placed part on a slicing surface: offsets c_k and the region of each layer.

Layer k lies on z = S(x, y) + c_k, with c_0 = min over the part of (z - S) + h and
c_k = c_0 + k h, as many as needed for c_k to reach max(z - S). Its region is the part's section
by the surface S + c_k - h/2 (the middle of the layer, as planar slicers do), projected onto XY:
a shapely MultiPolygon with holes and several islands.

Also here, for the other stages:
- :func:`layer_offsets`: the offsets c_k alone (cheap).
- :func:`section_rings`: the chained 3-D loops of any set of offsets (points on the part's
  surface and on S + offset), e.g. for the clearance check or a plan picture.
- :func:`prepare`: the refined mesh and its sheared heights, reusable for several calls.
- :func:`camber.slicer.verticals.part_z_range` (module :mod:`.verticals`): the part's bottom and
  top z over arrays of XY points, e.g. for flow near the bed or above a planar base.

The last layer's region can be empty where the part's top lies in the lower half of that layer;
a layer whose surface misses the part has an empty MultiPolygon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon

from .errors import SlicerInputError
from .intersect import Rings, intersect
from .mesh import PlacedMesh
from .regions import build_regions
from .subdivide import TooManyFacets, max_edge_for, refine
from .surfaces import Planar, Quadratic, Surface

#: Facets are refined until the surface departs from their plane by at most this (mm).
FLAT_TOL = 1e-3


@dataclass(frozen=True)
class Layer:
    """One layer: it lies on z = S(x, y) + offset.

    Attributes:
        k: layer index, 0 at the bottom.
        offset: c_k in mm.
        region: the part's section at c_k - h/2 in XY (mm): polygons with holes, possibly
            several islands, empty where the surface misses the part.
    """

    k: int
    offset: float
    region: MultiPolygon


@dataclass(frozen=True)
class Prepared:
    """A placed part refined for one surface.

    Attributes:
        vertices: (V', 3) mm, the placed vertices plus the refinement's midpoints.
        faces: (F', 3) int64, oriented outwards like the placed mesh.
        sheared: (V',) z - S(x, y) at each vertex (mm).
        surface: the surface (None when planar).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    sheared: NDArray[np.float64]
    surface: Surface | None


def prepare(placed: PlacedMesh, surface: Surface, flat_tol: float = FLAT_TOL) -> Prepared:
    """Refine the placed mesh until `surface` is flat over every facet within `flat_tol` mm.

    A surface with zero curvature (planar) needs no refinement.
    """
    curvature = float(surface.max_second_derivative)
    if not (math.isfinite(curvature) and curvature >= 0):
        raise SlicerInputError(f"surface '{surface.spec()}' has no finite curvature bound")
    try:
        metric = None
        if isinstance(surface, Quadratic) and curvature > 0:
            # the Hessian diag(2A, 2B) over its bound: no splits where S is straight
            metric = np.diag([2.0 * surface.A, 2.0 * surface.B]) / curvature
        v, f = refine(placed.vertices, placed.faces, max_edge_for(curvature, flat_tol),
                      metric=metric)
    except TooManyFacets:
        raise SlicerInputError(
            f"surface '{surface.spec()}' is too strongly curved for this part (its facets "
            "would need refining into more than 12 million)", placed.path or None) from None
    sheared = v[:, 2] - np.asarray(surface.height(v[:, 0], v[:, 1]), dtype=np.float64)
    return Prepared(v, f, sheared, None if isinstance(surface, Planar) else surface)


def layer_offsets(sheared: NDArray[np.float64], layer_height: float) -> NDArray[np.float64]:
    """c_k for k = 0..n-1 (mm) from the sheared heights z - S of the part's vertices (mm)."""
    if not (math.isfinite(layer_height) and layer_height > 0):
        raise SlicerInputError(f"layer height must be a positive number of mm, not {layer_height}")
    lo = float(sheared.min())
    hi = float(sheared.max())
    n = max(1, math.ceil((hi - lo) / layer_height - 1e-9))
    return lo + layer_height * (1.0 + np.arange(n, dtype=np.float64))


def section_rings(prepared: Prepared, offsets: NDArray[np.float64]) -> Rings:
    """The chained section loops of the part by z = S + offset for each offset (ascending, mm).

    Ring points are 3-D: on the part's facets and on their surface (to rounding error).
    """
    return intersect(prepared.vertices, prepared.faces, prepared.surface,
                     np.asarray(offsets, dtype=np.float64), sheared=prepared.sheared)


def slice_layers(placed: PlacedMesh, surface: Surface, layer_height: float,
                 warnings: list[str] | None = None) -> list[Layer]:
    """All layers of the part on `surface` with layer height `layer_height` (mm).

    Warnings (open chains closed or dropped on an open mesh) are appended to `warnings`, or to
    `placed.warnings` when no list is given.
    """
    prepared = prepare(placed, surface)
    offsets = layer_offsets(prepared.sheared, layer_height)
    rings = section_rings(prepared, offsets - 0.5 * layer_height)
    sink = placed.warnings if warnings is None else warnings
    sink.extend(w for w in rings.warnings if w not in sink)
    regions = build_regions(rings, len(offsets))
    return [Layer(k, float(c), region) for k, (c, region) in enumerate(zip(offsets, regions,
                                                                          strict=True))]
