"""The part along vertical lines: where its surface lies above given XY points.

:func:`part_z_range` gives, for arrays of XY points, the lowest and highest z where the part's
surface crosses the vertical line through each point (NaN where the line misses the part). It
serves flow near the bed and above a planar base (how much material is under a layer), the
clearance check (the part's top), and plan pictures.

Method: facets are binned into a uniform XY grid by their bounding boxes; each point is tested
only against the facets of its cell (barycentric coordinates, vectorized over all
(point, facet) pairs at once). Vertical facets (no XY area) are skipped: they add no heights
that their neighbours do not give. Cost on 3DBenchy (225k facets): about 0.3 s to build the
index and 0.7 s per 100k points on this machine; a 10k-facet part is far cheaper. Units: mm.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mesh import PlacedMesh

#: Grid cell size in units of the mean facet spacing sqrt(footprint area / facets).
CELL_FACTOR = 3.0

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def _ranges(start: IntArray, count: IntArray) -> tuple[IntArray, IntArray]:
    """Expand integer ranges: (owner index, value) for value in start[i] .. start[i]+count[i]-1."""
    total = int(count.sum())
    owner = np.repeat(np.arange(len(start), dtype=np.int64), count)
    first = np.cumsum(count) - count
    value = np.repeat(start, count) + (np.arange(total, dtype=np.int64) - np.repeat(first, count))
    return owner, value


class VerticalIndex:
    """A placed mesh's facets binned by XY for repeated vertical queries.

    Attributes:
        tri: (F', 3, 3) the facets with XY area, mm.
        origin: (2,) lower-left corner of the grid, mm.
        cell: the grid's cell size, mm.
        shape: (nx, ny) cells.
    """

    def __init__(self, vertices: FloatArray, faces: IntArray) -> None:
        tri = vertices[faces]
        e1 = tri[:, 1, :2] - tri[:, 0, :2]
        e2 = tri[:, 2, :2] - tri[:, 0, :2]
        area2 = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        scale = float(np.ptp(vertices[:, :2], axis=0).max()) if len(vertices) else 1.0
        keep = np.abs(area2) > 1e-12 * max(scale, 1e-9) ** 2
        self.tri = tri[keep]
        self._area2 = area2[keep]
        lo = self.tri[:, :, :2].min(axis=1) if len(self.tri) else np.zeros((0, 2))
        hi = self.tri[:, :, :2].max(axis=1) if len(self.tri) else np.zeros((0, 2))
        self.origin = lo.min(axis=0) if len(lo) else np.zeros(2)
        extent = (hi.max(axis=0) - self.origin) if len(hi) else np.ones(2)
        # about two facets per cell for an even mesh
        n = max(len(self.tri), 1)
        self.cell = max(math.sqrt(float(extent[0] * extent[1]) / n) * CELL_FACTOR,
                        float(extent.max()) / 4096, 1e-6)
        # per facet, u, v (barycentric) and z as affine functions of (x, y): (F', 3, 3)
        t0 = self.tri[:, 0]
        e1 = self.tri[:, 1] - t0
        e2 = self.tri[:, 2] - t0
        inv = 1.0 / self._area2
        ux, uy = e2[:, 1] * inv, -e2[:, 0] * inv
        vx, vy = -e1[:, 1] * inv, e1[:, 0] * inv
        u0 = -(ux * t0[:, 0] + uy * t0[:, 1])
        v0 = -(vx * t0[:, 0] + vy * t0[:, 1])
        zx = ux * e1[:, 2] + vx * e2[:, 2]
        zy = uy * e1[:, 2] + vy * e2[:, 2]
        z0 = t0[:, 2] + u0 * e1[:, 2] + v0 * e2[:, 2]
        self._affine = np.stack([np.stack([u0, ux, uy], 1), np.stack([v0, vx, vy], 1),
                                 np.stack([z0, zx, zy], 1)], axis=1)
        self.shape = (int(extent[0] // self.cell) + 1, int(extent[1] // self.cell) + 1)
        i0 = ((lo - self.origin) // self.cell).astype(np.int64)
        i1 = ((hi - self.origin) // self.cell).astype(np.int64)
        i0 = np.minimum(i0, np.array(self.shape) - 1)
        i1 = np.minimum(i1, np.array(self.shape) - 1)
        w = i1[:, 0] - i0[:, 0] + 1
        h = i1[:, 1] - i0[:, 1] + 1
        facet, k = _ranges(np.zeros(len(w), dtype=np.int64), w * h)
        cx = i0[facet, 0] + k % w[facet]
        cy = i0[facet, 1] + k // w[facet]
        cell_id = cx * self.shape[1] + cy
        order = np.argsort(cell_id, kind="stable")
        self._facets = facet[order]
        n_cells = self.shape[0] * self.shape[1]
        self._start = np.searchsorted(cell_id[order], np.arange(n_cells + 1))

    def _hits(self, px: FloatArray, py: FloatArray, pts: IntArray, start: IntArray,
              count: IntArray, bottom: FloatArray, top: FloatArray) -> None:
        """Test points `pts` against the facets of their cells; fold hits into bottom/top."""
        which, slot = _ranges(start, count)
        p = pts[which]
        coef = self._affine[self._facets[slot]]  # (P, 3, 3)
        x, y = px[p], py[p]
        u = coef[:, 0, 0] + coef[:, 0, 1] * x + coef[:, 0, 2] * y
        v = coef[:, 1, 0] + coef[:, 1, 1] * x + coef[:, 1, 2] * y
        eps = 1e-12
        hit = (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
        ph = p[hit]
        c = coef[hit, 2]
        z = c[:, 0] + c[:, 1] * x[hit] + c[:, 2] * y[hit]
        np.minimum.at(bottom, ph, z)
        np.maximum.at(top, ph, z)

    def z_range(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(bottom, top): lowest and highest z of the part's surface over each point (mm).

        Args:
            x, y: arrays of XY points (mm), broadcast together.

        Returns:
            Two arrays of the broadcast shape; NaN where the vertical line misses the part.
        """
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        px, py = xa.ravel(), ya.ravel()
        bottom = np.full(px.shape, np.inf)
        top = np.full(px.shape, -np.inf)
        if len(self.tri):
            ix = np.floor((px - self.origin[0]) / self.cell)
            iy = np.floor((py - self.origin[1]) / self.cell)
            inside = (ix >= 0) & (iy >= 0) & (ix < self.shape[0]) & (iy < self.shape[1])
            pts = np.flatnonzero(inside)
            cid = ix[pts].astype(np.int64) * self.shape[1] + iy[pts].astype(np.int64)
            start = self._start[cid]
            count = self._start[cid + 1] - start
            # chunks of about a million (point, facet) pairs bound the memory
            step = 1_000_000
            marks = np.arange(1, 1 + int(count.sum()) // step) * step
            bounds = np.searchsorted(np.cumsum(count), marks)
            for chunk in np.split(np.arange(len(pts)), bounds):
                self._hits(px, py, pts[chunk], start[chunk], count[chunk], bottom, top)
        missed = ~np.isfinite(bottom)
        bottom[missed] = np.nan
        top[missed] = np.nan
        return bottom.reshape(xa.shape), top.reshape(xa.shape)


def part_z_range(placed: PlacedMesh, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Lowest and highest z of the part's surface over each XY point (mm; NaN off the part).

    Builds a :class:`VerticalIndex` each call; keep one for repeated queries.
    """
    return VerticalIndex(placed.vertices, placed.faces).z_range(x, y)
