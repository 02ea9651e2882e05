"""The exact clearance test: a raster heightmap of printed material, built in print order, and
the head's underside tested against it at sample points of every move.

Material is the beads' centre lines, sampled every half cell along each extrusion at the nozzle
tip's height; each fine grid cell (`cell` mm) keeps its highest sample and where it lies, and a
coarse grid (blocks of `factor` x `factor` cells) keeps the block maxima.

A test point p (time t, the move index plus the fraction along it) sees material laid before
t: whatever is already in the grids (deposited in chunks, in time order) plus the material of
its own chunk laid before t (compared pairwise). Its interference is

    max over material q within the head's radius of  H(q) - z(p) - u(|q - p|),

u the head's underside (:class:`~camber.slicer.head.HeadModel`), material inside the exempt
radius ignored. The coarse grid gives an upper and a lower bound per point (u at the nearest
and farthest corner of each block); only points whose bounds straddle the tolerance get the
fine test, and then only in the blocks whose bound exceeds it.

Units: mm. Arrays: points (N, 3); times (N,) float.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .head import HeadModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Radial step (mm) of the tabulated head underside.
TABLE_STEP = 0.005


@dataclass(frozen=True)
class Samples:
    """Points sampled along moves, in time order.

    Attributes:
        xyz: (S, 3) positions (mm).
        t: (S,) time = move index + fraction along the move (point 0 of the job has t = 0).
        move: (S,) int index of the move each sample lies on.
    """

    xyz: FloatArray
    t: FloatArray
    move: IntArray


def densify(points: FloatArray, moves: IntArray, spacing: float) -> Samples:
    """Samples at most `spacing` mm apart (in XY) along the given moves, both ends included
    (once: a move that follows the previous one in `moves` starts where that one ends).

    Args:
        points: (N, 3) toolpath points; move i runs from points[i] to points[i + 1].
        moves: (M,) indices of the moves to sample, increasing.
        spacing: largest XY distance between samples (mm).
    """
    moves = np.asarray(moves, dtype=np.int64)
    if moves.size == 0:
        return Samples(np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64))
    a = points[moves]
    b = points[moves + 1]
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    n = np.maximum(np.ceil(length / spacing).astype(np.int64), 1)
    counts = n + 1  # both ends
    owner = np.repeat(np.arange(moves.size), counts)
    starts = np.cumsum(counts) - counts
    j = np.arange(owner.size) - starts[owner]
    frac = j / n[owner]
    # the start of a move that follows the previous one in the list is that one's end
    keep = np.ones(owner.size, dtype=bool)
    follows = np.r_[False, np.diff(moves) == 1]
    keep[starts[follows]] = False
    owner, frac = owner[keep], frac[keep]
    xyz = a[owner] + frac[:, None] * (b - a)[owner]
    mv = moves[owner]
    return Samples(xyz, mv + frac, mv)


@dataclass
class Heightmap:
    """Fine and coarse rasters of the printed material's top height (mm, -inf = nothing).

    The fine grid's cell (i, j) spans [x0 + i c, x0 + (i+1) c) x [y0 + j c, y0 + (j+1) c) and
    holds the highest bead sample that fell in it: height `fine`, position (`fx`, `fy`).
    """

    x0: float
    y0: float
    cell: float
    factor: int
    fine: FloatArray
    coarse: FloatArray
    fx: FloatArray
    fy: FloatArray

    @classmethod
    def covering(cls, lo: FloatArray, hi: FloatArray, margin: float, cell: float,
                 factor: int) -> Heightmap:
        """An empty heightmap over the XY box [lo, hi] grown by `margin` (mm)."""
        size = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float) + 2 * margin
        block = cell * factor
        nc = np.maximum(np.ceil(size / block).astype(int) + 1, 1)
        nf = nc * factor
        return cls(float(lo[0] - margin), float(lo[1] - margin), cell, factor,
                   np.full((int(nf[0]), int(nf[1])), -np.inf),
                   np.full((int(nc[0]), int(nc[1])), -np.inf),
                   np.zeros((int(nf[0]), int(nf[1]))), np.zeros((int(nf[0]), int(nf[1]))))

    def deposit(self, xyz: FloatArray) -> None:
        """Raise each cell to the highest bead sample in it, remembering where that sample is.

        Args:
            xyz: (M, 3) bead centre-line samples (mm), at most half a cell apart.
        """
        if len(xyz) == 0:
            return
        c = self.cell
        nx, ny = self.fine.shape
        ci = np.clip(np.floor((xyz[:, 0] - self.x0) / c).astype(np.int64), 0, nx - 1)
        cj = np.clip(np.floor((xyz[:, 1] - self.y0) / c).astype(np.int64), 0, ny - 1)
        flat = ci * ny + cj
        order = np.lexsort((xyz[:, 2], flat))
        last = np.r_[np.diff(flat[order]) != 0, True]
        top = order[last]  # the highest sample of each touched cell
        cell_ids = flat[top]
        fine = self.fine.reshape(-1)
        higher = xyz[top, 2] > fine[cell_ids]
        ids, src = cell_ids[higher], top[higher]
        fine[ids] = xyz[src, 2]
        self.fx.reshape(-1)[ids] = xyz[src, 0]
        self.fy.reshape(-1)[ids] = xyz[src, 1]
        np.maximum.at(self.coarse, (ci[src] // self.factor, cj[src] // self.factor), xyz[src, 2])


@dataclass(frozen=True)
class Hits:
    """Interference found at test points.

    Attributes:
        index: (K,) indices into the tested samples.
        amount: (K,) interference (mm) above the tolerance's threshold (the full amount).
        radius: (K,) distance (mm) from the axis at which the worst interference occurs.
    """

    index: IntArray
    amount: FloatArray
    radius: FloatArray


@dataclass(frozen=True)
class Bounds:
    """Coarse bounds of a set of test points against every block of the coarse stencil.

    Attributes:
        upper: (T,) upper bound on each point's interference (mm).
        lower: (T,) lower bound (mm); `lower_radius` (T,) where it is attained (mm).
        block_upper: (T, K) upper bound per stencil block.
        bi, bj: (T, K) coarse block indices of the stencil.
    """

    upper: FloatArray
    lower: FloatArray
    lower_radius: FloatArray
    block_upper: FloatArray
    bi: IntArray
    bj: IntArray


class ExactTester:
    """Tests points against the heightmap and their own chunk's earlier material.

    Material is its beads' centre lines (heights at the nozzle tip); the exempt radius (tip
    radius + one line width) covers the bead's own width and its neighbour.
    """

    def __init__(self, head: HeadModel, hmap: Heightmap, tolerance: float = 0.0) -> None:
        self.head = head
        self._tol = tolerance
        self._u_min = float(head.underside(np.array([head.exempt]))[0])
        self.hmap = hmap
        self.reach = head.radius  # beyond: gantry, checked globally
        block = hmap.cell * hmap.factor
        k = math.ceil(self.reach / block) + 1
        di, dj = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1), indexing="ij")
        keep = np.maximum(np.hypot(np.abs(di) - 1, np.abs(dj) - 1), 0) * block <= self.reach
        self._coarse_off = np.stack([di[keep], dj[keep]], axis=1)
        # u tabulated at the left end of bins of TABLE_STEP mm (u never decreases outwards, so
        # this errs by at most TABLE_STEP x the steepest part slope, on the safe side);
        # the last entry (beyond the head's radius) is +inf: the gantry is checked globally
        n = math.ceil(self.reach / TABLE_STEP) + 1
        r = np.arange(n) * TABLE_STEP
        table = np.where(r > self.reach, np.inf, head.underside(r))
        self._table = np.r_[table, np.inf]
        self._n = n
        f = hmap.factor
        a, b = np.meshgrid(np.arange(f), np.arange(f), indexing="ij")
        self._sub = np.stack([a.ravel(), b.ravel()], axis=1)

    def _u(self, d: FloatArray) -> FloatArray:
        """Underside at distance d (table lookup), +inf beyond the head's radius."""
        idx = np.minimum((d * (1.0 / TABLE_STEP)).astype(np.int64), self._n)
        return np.asarray(self._table[idx], dtype=float)

    def coarse_bounds(self, xyz: FloatArray) -> Bounds:
        """Bounds on the interference (mm) of points (T, 3) from the coarse grid."""
        h = self.hmap
        block = h.cell * h.factor
        ci = np.floor((xyz[:, 0] - h.x0) / block).astype(np.int64)
        cj = np.floor((xyz[:, 1] - h.y0) / block).astype(np.int64)
        ii = ci[:, None] + self._coarse_off[None, :, 0]
        jj = cj[:, None] + self._coarse_off[None, :, 1]
        hz = h.coarse[ii, jj]  # the grid's margin covers every stencil (see exact_check)
        # blocks no point can collide with (not higher than the lowest part of the head
        # above any of the points) are dropped for the whole chunk
        useful = np.flatnonzero((hz - xyz[:, 2:3]).max(axis=0) > self._u_min + self._tol)
        ii, jj, hz = ii[:, useful], jj[:, useful], hz[:, useful]
        off = self._coarse_off[useful]
        # distance from p to the nearest and the farthest point of each block (float32: mm
        # to well under a micron at bed scale)
        fx = ((h.x0 + ci * block) - xyz[:, 0]).astype(np.float32)
        fy = ((h.y0 + cj * block) - xyz[:, 1]).astype(np.float32)
        bx0 = fx[:, None] + (off[None, :, 0] * block).astype(np.float32)
        by0 = fy[:, None] + (off[None, :, 1] * block).astype(np.float32)
        nx = np.maximum(np.maximum(bx0, -(bx0 + block)), 0.0)
        ny = np.maximum(np.maximum(by0, -(by0 + block)), 0.0)
        dmin = np.hypot(nx, ny)
        dmax = np.hypot(np.maximum(np.abs(bx0), np.abs(bx0 + block)),
                        np.maximum(np.abs(by0), np.abs(by0 + block)))
        z = xyz[:, 2:3]
        ex = self.head.exempt
        # upper: u at the nearest point outside the exempt radius (u never decreases outwards)
        u_up = np.where(dmax < ex, np.inf, self._u(np.maximum(dmin, ex)))
        block_upper = hz - z - u_up
        # lower: the block's highest sample is somewhere in it, so at most dmax away
        u_lo = np.where((dmin >= ex) & (dmax <= self.reach), self._u(dmax), np.inf)
        lo_all = hz - z - u_lo
        rows = np.arange(len(xyz))
        if not useful.size:
            none = np.full(len(xyz), -np.inf)
            return Bounds(none, none.copy(), np.zeros(len(xyz)), block_upper, ii, jj)
        arg = np.argmax(lo_all, axis=1)
        return Bounds(block_upper.max(axis=1), lo_all[rows, arg], dmax[rows, arg],
                      block_upper, ii, jj)

    def refine(self, xyz: FloatArray, bounds: Bounds, rows: IntArray,
               threshold: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Exact (cell-sample) interference of the points `rows` of a bounds set.

        Only blocks whose upper bound exceeds the point's `threshold` (mm) are opened.
        Returns (amount mm, radius mm) per row; -inf where no opened block gives more.
        """
        h = self.hmap
        out = np.full(len(rows), -np.inf)
        rad = np.zeros(len(rows))
        if len(rows) == 0:
            return out, rad
        bu = bounds.block_upper[rows]
        pr, pk = np.nonzero(bu > threshold[:, None])
        if pr.size == 0:
            return out, rad
        fi = bounds.bi[rows][pr, pk][:, None] * h.factor + self._sub[None, :, 0]
        fj = bounds.bj[rows][pr, pk][:, None] * h.factor + self._sub[None, :, 1]
        hz = h.fine[fi, fj]
        p = xyz[rows][pr]
        d = np.hypot(h.fx[fi, fj] - p[:, 0:1], h.fy[fi, fj] - p[:, 1:2])
        val = hz - p[:, 2:3] - self._u(d)
        arg = np.argmax(val, axis=1)
        best = val[np.arange(len(pr)), arg]
        best_d = d[np.arange(len(pr)), arg]
        # max per row (pairs come sorted by row)
        np.maximum.at(out, pr, best)
        is_best = best >= out[pr]
        rad[pr[is_best]] = best_d[is_best]
        return out, rad

    def pairwise(self, test: FloatArray, test_t: FloatArray, mat: FloatArray,
                 mat_t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(interference mm, radius mm) of test points against material samples laid before
        each of them (both small sets: one chunk)."""
        if len(mat) == 0 or len(test) == 0:
            return np.full(len(test), -np.inf), np.zeros(len(test))
        d = np.hypot(mat[None, :, 0] - test[:, 0:1], mat[None, :, 1] - test[:, 1:2])
        val = mat[None, :, 2] - test[:, 2:3] - self._u(d)
        val = np.where(mat_t[None, :] < test_t[:, None], val, -np.inf)
        arg = np.argmax(val, axis=1)
        rows = np.arange(len(test))
        return val[rows, arg], d[rows, arg]


def exact_check(head: HeadModel, material: Samples, tests: Samples, flagged: IntArray,
                tolerance: float, cell: float = 0.25, factor: int = 6,
                chunk_points: int = 128, chunk_material: int = 800, refine: int = 16) -> Hits:
    """Test the flagged test samples exactly, in time order.

    Args:
        head: the head's underside.
        material: bead centre-line samples of every extrusion (spacing <= cell / 2), time order.
        tests: all test samples (time order); `flagged` (K,) indexes the ones to test.
        tolerance: interference allowed (mm).
        cell: fine grid cell (mm); factor: fine cells per coarse block side.
        chunk_points, chunk_material: chunk limits (test points; material samples inside).
        refine: per chunk, how many points that the coarse lower bound already shows colliding
            get their amount refined on the fine grid (the worst ones; the rest keep the
            lower bound as their amount).

    Returns:
        The flagged points whose interference exceeds `tolerance`.
    """
    empty = Hits(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0))
    flagged = np.asarray(flagged, dtype=np.int64)
    if flagged.size == 0 or len(material.xyz) == 0:
        return empty
    mat_xyz, mat_t = material.xyz, material.t
    lo, hi = mat_xyz[:, :2].min(axis=0), mat_xyz[:, :2].max(axis=0)
    # a point farther than the head's radius from all material cannot collide: drop it, so
    # that every remaining point's stencil lies inside the grid's margin
    fxy = tests.xyz[flagged, :2]
    inside = np.all((fxy >= lo - head.radius) & (fxy <= hi + head.radius), axis=1)
    flagged = flagged[inside]
    if flagged.size == 0:
        return empty
    hmap = Heightmap.covering(lo, hi, 2 * head.radius + 3 * cell * factor, cell, factor)
    tester = ExactTester(head, hmap, tolerance)
    # material index where each flagged point's time begins (material strictly before it)
    mat_end = np.searchsorted(mat_t, tests.t[flagged], side="left")
    deposited = 0
    found: list[tuple[IntArray, FloatArray, FloatArray]] = []
    start, k = 0, flagged.size
    while start < k:
        # a chunk of flagged points whose own material window stays small
        stop = min(start + chunk_points, k)
        if mat_end[stop - 1] - mat_end[start] > chunk_material:
            stop = start + max(int(np.searchsorted(mat_end[start:stop],
                                                   mat_end[start] + chunk_material,
                                                   side="right")) - 1, 1)
        first, last = int(mat_end[start]), int(mat_end[stop - 1])
        if first > deposited:
            hmap.deposit(mat_xyz[deposited:first])
            deposited = first
        sel = flagged[start:stop]
        pts = tests.xyz[sel]
        b = tester.coarse_bounds(pts)
        decided = b.lower > tolerance
        amount = np.where(decided, b.lower, -np.inf)
        radius = np.where(decided, b.lower_radius, 0.0)
        unsure = np.flatnonzero((b.upper > tolerance) & ~decided)
        top = np.flatnonzero(decided)
        if top.size > refine:
            top = top[np.argsort(amount[top])[-refine:]]
        rows = np.concatenate([unsure, top])
        if rows.size:
            thr = np.maximum(amount[rows], tolerance)
            f_amt, f_rad = tester.refine(pts, b, rows, thr)
            better = f_amt > amount[rows]
            amount[rows[better]] = f_amt[better]
            radius[rows[better]] = f_rad[better]
        if last > first:  # material of this chunk laid before each point
            # every second sample (a quarter cell apart) is dense enough pairwise
            p_amt, p_rad = tester.pairwise(pts, tests.t[sel], mat_xyz[first:last:2],
                                           mat_t[first:last:2])
            better = p_amt > amount
            amount = np.where(better, p_amt, amount)
            radius = np.where(better, p_rad, radius)
        bad = np.flatnonzero(amount > tolerance)
        if bad.size:
            found.append((sel[bad], amount[bad], radius[bad]))
        start = stop
    if not found:
        return empty
    return Hits(np.concatenate([f[0] for f in found]), np.concatenate([f[1] for f in found]),
                np.concatenate([f[2] for f in found]))
