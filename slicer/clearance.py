"""Clearance and reach: refuse a toolpath the head would hit or the machine cannot reach.

Public API (the contract in DEVELOPING.md):

- :class:`Violation` — one record (or a merged run of adjacent violating moves).
- :class:`CheckReport` — the violations plus a summary; ``.ok`` and ``.to_json()``.
- :func:`check_toolpath` — the whole check of a job.

Units: mm and degrees throughout.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .head import HeadModel
from .heightmap import Samples
from .profile import Profile
from .surfaces import Surface
from .toolpath import Toolpath

FloatArray = NDArray[np.float64]

#: Default collision tolerance: material may stand this far (mm) above the head's underside.
DEFAULT_TOLERANCE = 0.05


@dataclass(frozen=True)
class Violation:
    """Where the head collides with printed material or the machine cannot reach.

    Attributes:
        layer: layer index k of the (first) offending move (-1 before the first layer).
        x, y, z: machine coordinates (mm) of the worst point of the run.
        what: the part that collides or the limit ("nozzle cone", "nozzle hex", "heater block",
            "gantry", "build volume x", "joint J2", ...).
        amount: how far, in `unit` (mm of interference or outside a range, degrees past a
            joint limit); the worst over the run.
        unit: "mm" or "deg".
        move: index of the first offending move in the toolpath.
        count: number of adjacent offending moves merged into this record.
    """

    layer: int
    x: float
    y: float
    z: float
    what: str
    amount: float
    unit: str
    move: int
    count: int = 1

    def to_json(self) -> dict[str, Any]:
        """The record as plain JSON types (coordinates rounded to microns)."""
        d = asdict(self)
        for k in ("x", "y", "z"):
            d[k] = round(float(d[k]), 3)
        d["amount"] = round(float(d["amount"]), 4)
        return d

    def line(self) -> str:
        """One human-readable line, e.g. `layer 12 at x=101.20 y=95.00 z=3.40: heater block ...`."""
        runs = f" ({self.count} moves from move {self.move})" if self.count > 1 else (
            f" (move {self.move})")
        verb = "out of range by" if self.what.startswith(("build volume", "joint", "arm")) else (
            "collides by")
        return (f"layer {self.layer} at x={self.x:.2f} y={self.y:.2f} z={self.z:.2f}: "
                f"{self.what} {verb} {self.amount:.3f} {self.unit}{runs}")


@dataclass
class CheckReport:
    """The result of a clearance and reach check.

    Attributes:
        violations: merged violation records in toolpath order.
        summary: counts and figures (moves checked, layers, time, worst amount per kind...).
    """

    violations: list[Violation] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when nothing collides and everything is in reach."""
        return not self.violations

    def to_json(self) -> dict[str, Any]:
        """`{"ok": bool, "violations": [records], "summary": {...}}`."""
        return {
            "ok": self.ok,
            "violations": [v.to_json() for v in self.violations],
            "summary": dict(self.summary),
        }

    def by_what(self) -> dict[str, dict[str, Any]]:
        """Per colliding part or limit: records, moves, layer range and the worst record."""
        out: dict[str, dict[str, Any]] = {}
        for v in self.violations:
            d = out.setdefault(v.what, {"records": 0, "moves": 0, "first_layer": v.layer,
                                        "last_layer": v.layer, "worst": v})
            d["records"] += 1
            d["moves"] += v.count
            d["first_layer"] = min(d["first_layer"], v.layer)
            d["last_layer"] = max(d["last_layer"], v.layer)
            if v.amount > d["worst"].amount:
                d["worst"] = v
        return out

    def lines(self, limit: int = 20) -> list[str]:
        """Human-readable report lines: one summary per part or limit (layers, worst place),
        then the records in toolpath order (at most `limit`, then a count of the rest)."""
        out = []
        for what, d in self.by_what().items():
            w = d["worst"]
            out.append(f"{what}: {d['moves']} moves in {d['records']} runs, layers "
                       f"{d['first_layer']}..{d['last_layer']}; worst {w.amount:.3f} {w.unit} "
                       f"at layer {w.layer} x={w.x:.2f} y={w.y:.2f} z={w.z:.2f}")
        out += [v.line() for v in self.violations[:limit]]
        if len(self.violations) > limit:
            out.append(f"... and {len(self.violations) - limit} more")
        return out


#: Largest XY spacing (mm) of the exact test's points along a travel (finer: a travel can
#: cross a narrow ridge) and along an extrusion.
TEST_SPACING = 0.5
TEST_SPACING_EXTRUDING = 1.0
#: Fine heightmap cell (mm); material samples are laid at half of it.
CELL = 0.25
#: Violations of one kind this many moves apart (in one layer) are merged into one record.
MERGE_GAP = 12
#: Largest allowance (mm) for z - S departing from its chord between the filter's samples
#: (the curvature sets their spacing; each sample gets the allowance of its own segments).
SAG = 0.02


def upward_curvature(surface: Surface) -> float:
    """An upper bound (1/mm) on the surface's second derivative along any XY direction, signed:
    the rise of S over a distance r from p is at most |grad S(p)| r + this * r^2 / 2."""
    from .surfaces import Planar, Quadratic

    if isinstance(surface, Planar):
        return 0.0
    if isinstance(surface, Quadratic):
        return 2.0 * max(surface.A, surface.B, 0.0)
    return float(surface.max_second_derivative)


def move_groups(toolpath: Toolpath) -> NDArray[np.int64]:
    """(N-1,) group index of each move: runs of consecutive moves with the same layer."""
    if toolpath.n_moves == 0:
        return np.zeros(0, dtype=np.int64)
    change = np.r_[True, np.diff(toolpath.layer) != 0]
    return np.cumsum(change).astype(np.int64) - 1


@dataclass(frozen=True)
class FilterSamples(Samples):
    """Samples for the closed-form filter: every toolpath point (point j at time j, on move
    j - 1) plus interior points of moves longer than the spacing.

    Attributes:
        is_point: (S,) True for toolpath points (they also start move `move` + 1).
        segment: (S,) XY length (mm) of the longest sub-segment the sample ends or starts.
    """

    is_point: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    segment: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def filter_samples(toolpath: Toolpath, spacing: float) -> tuple[FilterSamples, Samples]:
    """(test samples, material samples) for the closed-form filter, both in time order.

    Material: the toolpath points that end or start an extrusion, and interior samples of
    long extrusions (z is linear along a move; the sag of z - S between samples is the
    caller's allowance).
    """
    pts = toolpath.points
    n = len(pts)
    d = pts[1:, :2] - pts[:-1, :2]
    length = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    extra = np.zeros(n, dtype=np.int64)  # interior samples after point j (on move j)
    extra[:-1] = np.maximum(np.ceil(length / spacing).astype(np.int64) - 1, 0)
    pos = np.arange(n) + np.concatenate([[0], np.cumsum(extra[:-1])])  # where point j goes
    total = n + int(extra.sum())
    owner = np.repeat(np.arange(n), extra)  # the move of each interior sample
    k = np.arange(owner.size) - np.repeat(pos - np.arange(n) , extra) + 1
    frac = k / (extra[owner] + 1.0) if owner.size else np.zeros(0)
    is_point = np.zeros(total, dtype=bool)
    is_point[pos] = True
    xyz = np.empty((total, 3))
    t = np.empty(total)
    move = np.empty(total, dtype=np.int64)
    xyz[pos] = pts
    t[pos] = np.arange(n)
    move[pos] = np.maximum(np.arange(n) - 1, 0)
    inner_at = ~is_point
    xyz[inner_at] = pts[owner] + frac[:, None] * (pts[owner + 1] - pts[owner])
    t[inner_at] = owner + frac
    move[inner_at] = owner
    sub = np.zeros(n)  # sub-segment length of move j (between its samples)
    sub[:-1] = length / (extra[:-1] + 1.0)
    seg = np.empty(total)
    seg[pos] = np.maximum(sub, np.r_[0.0, sub[:-1]])
    seg[inner_at] = sub[owner]
    tests = FilterSamples(xyz, t, move, is_point, seg)
    ext = toolpath.extruding
    # material: points that end (move j - 1) or start (move j) an extrusion, and the interior
    # samples of extrusions
    ext_pt = np.r_[False, ext] | np.r_[ext, False]
    mat = np.zeros(total, dtype=bool)
    mat[pos] = ext_pt
    mat[inner_at] = ext[owner] if owner.size else False
    mmove = move.copy()
    starts_ext = np.r_[ext, False] & ~np.r_[False, ext]  # point j only starts an extrusion
    mmove[pos[starts_ext]] = np.flatnonzero(starts_ext)
    return tests, Samples(xyz[mat], t[mat], mmove[mat])


def closed_form_bound(head: HeadModel, surface: Surface, tests: Samples, material: Samples,
                      groups: NDArray[np.int64], spacing: float = 0.0) -> FloatArray:
    """An upper bound (mm) on each test point's interference with the head's parts (not the
    gantry), from the surface alone: the closed-form first filter.

    With g = z - S(x, y) the height above the surface family, material at q stands at most
    G + S(q), G the largest g of material printed up to the point's layer near it (3 x 3 tiles
    of the head's radius), and S(q) - S(p) <= |grad S(p)| r + k r^2 / 2 (k from
    :func:`upward_curvature`). So the interference is at most
    ``max_r (|grad S(p)| r + k r^2 / 2 - u(r)) + G - g(p)``, checked at the underside's
    breakpoints (the bound is convex between them). For a uniform slope this is the slope
    against the limiting angle; at the block radius the rise against the block height.

    `spacing` (mm) is the largest XY distance between consecutive test samples along a move,
    so that the bound holds between them too (up to the sag allowance the caller adds).

    Returns:
        (T,) bound per test sample; -inf where no material is near.
    """
    if len(tests.xyz) == 0:
        return np.zeros(0)
    g_test = tests.xyz[:, 2] - surface.height(tests.xyz[:, 0], tests.xyz[:, 1])
    gx, gy = surface.gradient(tests.xyz[:, 0], tests.xyz[:, 1])
    slope = np.hypot(gx, gy)
    k = upward_curvature(surface)
    rs, us = head.breakpoints()
    shape_term = np.full(len(slope), -np.inf)
    for r, u in zip(rs, us, strict=True):  # a handful of breakpoints, each over all points
        np.maximum(shape_term, slope * r + (0.5 * k * r * r - u), out=shape_term)
    if len(material.xyz) == 0:
        return np.full(len(tests.xyz), -np.inf)
    # G per (group, tile): cumulative over groups, then the max over neighbouring tiles
    # tiles of the head's radius plus the sample spacing: a point between two samples then
    # has all material within the head's radius inside the 3 x 3 tiles of either sample
    tile = max(head.radius + spacing, 1.0)
    # material samples are among the test samples' positions (toolpath points and the same
    # interior samples), so the tests' box holds both
    lo = tests.xyz[:, :2].min(axis=0) - tile
    nt = np.floor((tests.xyz[:, :2].max(axis=0) - lo) / tile).astype(np.int64) + 2
    n_groups = int(groups.max()) + 1 if groups.size else 1

    def tile_of(xy: FloatArray) -> NDArray[np.int64]:
        t = np.floor((xy - lo) / tile).astype(np.int64)
        return np.asarray(t[:, 0] * nt[1] + t[:, 1], dtype=np.int64)

    g_mat = material.xyz[:, 2] - surface.height(material.xyz[:, 0], material.xyz[:, 1])
    flat_table: FloatArray = np.full((n_groups, int(nt[0] * nt[1])), -np.inf)
    np.maximum.at(flat_table, (groups[material.move], tile_of(material.xyz[:, :2])), g_mat)
    sx, sy = int(nt[0]), int(nt[1])
    table = np.maximum.accumulate(flat_table, axis=0).reshape(n_groups, sx, sy)
    padded = np.pad(table, ((0, 0), (1, 1), (1, 1)), constant_values=-np.inf)
    near = np.full((n_groups, sx, sy), -np.inf)
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            near = np.maximum(near, padded[:, di:di + sx, dj:dj + sy])
    near_flat = near.reshape(n_groups, -1)
    # a point before its group's first extrusion (a retraction or travel into the layer) sees
    # only the groups before it
    first_t = np.full(n_groups, np.inf)
    np.minimum.at(first_t, groups[material.move], material.t)
    g_of = groups[tests.move]
    g_of = np.where(tests.t <= first_t[g_of], g_of - 1, g_of)
    big = np.where(g_of >= 0, near_flat[np.maximum(g_of, 0), tile_of(tests.xyz[:, :2])], -np.inf)
    return np.asarray(shape_term + big - g_test, dtype=float)


def _merge_samples(a: Samples, b: Samples) -> Samples:
    """Two sample sets as one, in time order."""
    t = np.concatenate([a.t, b.t])
    order = np.argsort(t, kind="stable")
    return Samples(np.concatenate([a.xyz, b.xyz])[order], t[order],
                   np.concatenate([a.move, b.move])[order])


def _near_moves(toolpath: Toolpath, moves: NDArray[np.int64], tests: FloatArray,
                reach: float) -> NDArray[np.bool_]:
    """(M,) which of the moves can lie within `reach` mm (XY) of any test point (T, 3): moves
    with an end in a tile (side `reach`) next to a tile holding a test point, or longer than
    a tile."""
    if len(moves) == 0:
        return np.zeros(0, dtype=bool)
    tile = max(reach, 1.0)
    a = toolpath.points[moves, :2]
    b = toolpath.points[moves + 1, :2]
    lo = tests[:, :2].min(axis=0) - 2 * tile
    nt = np.floor((tests[:, :2].max(axis=0) + 2 * tile - lo) / tile).astype(np.int64) + 1
    marked = np.zeros((int(nt[0]), int(nt[1])), dtype=bool)
    ti = np.floor((tests[:, :2] - lo) / tile).astype(np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            marked[ti[:, 0] + di, ti[:, 1] + dj] = True

    def hit(xy: FloatArray) -> NDArray[np.bool_]:
        t = np.floor((xy - lo) / tile).astype(np.int64)
        ok = (t[:, 0] >= 0) & (t[:, 1] >= 0) & (t[:, 0] < nt[0]) & (t[:, 1] < nt[1])
        out = np.zeros(len(xy), dtype=bool)
        out[ok] = marked[t[ok, 0], t[ok, 1]]
        return out

    long = np.hypot(*(b - a).T) > tile
    return np.asarray(hit(a) | hit(b) | long, dtype=bool)


def gantry_hits(head: HeadModel, tests: Samples, material: Samples,
                tolerance: float) -> tuple[NDArray[np.int64], FloatArray]:
    """Test points where material printed before them (anywhere on the bed) stands higher than
    the gantry above the tip: (indices into tests, amounts in mm). Exact."""
    if head.gantry is None or len(material.xyz) == 0 or len(tests.xyz) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    top = np.maximum.accumulate(material.xyz[:, 2])
    idx = np.searchsorted(material.t, tests.t, side="left") - 1
    before = np.where(idx >= 0, top[np.maximum(idx, 0)], -np.inf)
    amount = before - tests.xyz[:, 2] - head.gantry
    bad = np.flatnonzero(amount > tolerance)
    return bad, amount[bad]


def check_toolpath(toolpath: Toolpath, profile: Profile, surface: Surface,
                   tolerance: float = DEFAULT_TOLERANCE, force_exact: bool = False) -> CheckReport:
    """Check every move of `toolpath` for head clearance and reach on `profile`.

    Reach: every point inside the build volume; for arms, within the joint limits.
    Clearance: first the closed form (:func:`closed_form_bound`) at points along every move
    (travel included) close enough that the surface's sag between them stays under
    :data:`SAG` (each point gets its own segments' sag as an allowance); the moves it cannot
    clear are tested exactly, at points every :data:`TEST_SPACING` mm along travels and
    :data:`TEST_SPACING_EXTRUDING` mm along extrusions, against the heightmap
    of the material printed before them (:func:`camber.slicer.heightmap.exact_check`). The
    gantry is checked exactly everywhere.

    Args:
        toolpath: the job (points (N, 3) mm).
        profile: machine profile (head geometry, build volume, arm).
        surface: the slicing surface the layers lie on (for the closed-form filter; any
            surface gives a valid bound, a fitting one a tight bound).
        tolerance: allowed interference in mm.
        force_exact: test every point on the heightmap, skipping the closed-form filter (for
            tests that compare the two).
    """
    import time

    from .heightmap import densify, exact_check
    from .reach import check_reach

    t0 = time.perf_counter()
    violations = check_reach(toolpath, profile)
    head = HeadModel.from_profile(profile)
    summary: dict[str, Any] = {
        "moves": int(toolpath.n_moves),
        "layers": int(np.count_nonzero(np.diff(toolpath.layer) != 0) + 1
                      - int(toolpath.layer[0] < 0))
        if toolpath.n_moves else 0,
        "tolerance_mm": tolerance,
        "surface": surface.spec(),
        "head_slope_limit_deg": round(head.uniform_slope_limit_deg(tolerance), 2),
    }
    clearance: list[Violation] = []
    if toolpath.n_moves:
        groups = move_groups(toolpath)
        ext = np.flatnonzero(toolpath.extruding)
        curv = abs(float(surface.max_second_derivative))
        spacing = max(min(head.radius, math.sqrt(8.0 * SAG / curv)) if curv > 0
                      else head.radius, 0.1)
        coarse_tests, ends = filter_samples(toolpath, spacing)
        if len(ext):
            gx, gy = surface.gradient(ends.xyz[:, 0], ends.xyz[:, 1])
            summary["max_slope_deg"] = round(float(np.degrees(np.arctan(
                np.hypot(gx, gy).max()))), 2)
        bound = closed_form_bound(head, surface, coarse_tests, ends, groups, spacing)
        bound += 2.0 * curv * coarse_tests.segment ** 2 / 8.0  # sag: the test's and material's
        if force_exact:
            bound[:] = np.inf
        hot = bound > tolerance
        # a flagged toolpath point flags both moves it joins
        flagged_moves = np.unique(np.concatenate([
            coarse_tests.move[hot], coarse_tests.move[hot & coarse_tests.is_point] + 1]))
        flagged_moves = flagged_moves[flagged_moves < toolpath.n_moves]
        summary["filter_points"] = len(coarse_tests.t)
        summary["exact_moves"] = int(flagged_moves.size)
        summary["exact_layers"] = int(np.unique(groups[flagged_moves]).size)
        if flagged_moves.size:
            printing = toolpath.extruding[flagged_moves]
            tests = _merge_samples(
                densify(toolpath.points, flagged_moves[printing], TEST_SPACING_EXTRUDING),
                densify(toolpath.points, flagged_moves[~printing], TEST_SPACING))
            upto = np.searchsorted(ext, flagged_moves.max(), side="right")
            near = ext[:upto][_near_moves(toolpath, ext[:upto], tests.xyz, head.radius)]
            material = densify(toolpath.points, near, CELL / 2.0)
            summary["exact_points"] = len(tests.t)
            hits = exact_check(head, material, tests, np.arange(len(tests.t)), tolerance,
                               cell=CELL)
            part = head.part_name(np.minimum(hits.radius, head.radius))
            clearance += merge_runs(tests.move[hits.index], hits.amount,
                                    tests.xyz[hits.index], toolpath,
                                    [head.name_of(int(i)) for i in part], "mm", gap=MERGE_GAP)
        g_idx, g_amt = gantry_hits(head, coarse_tests, ends, tolerance)
        clearance += merge_runs(coarse_tests.move[g_idx], g_amt, coarse_tests.xyz[g_idx],
                                toolpath, "gantry", "mm")
    violations = sorted(violations + clearance, key=lambda v: (v.move, v.what))
    summary["violations"] = len(violations)
    summary["collisions"] = len(clearance)
    summary["check_time_s"] = round(time.perf_counter() - t0, 3)
    return CheckReport(violations, summary)


def merge_runs(moves: np.ndarray, amounts: np.ndarray, where: np.ndarray, toolpath: Toolpath,
               what: str | list[str], unit: str, gap: int = 1) -> list[Violation]:
    """Merge violating moves into one record per run of adjacent moves in one layer.

    Args:
        moves: (M,) int indices of violating moves (any order, may repeat).
        amounts: (M,) float how far each violates (mm or deg).
        where: (M, 3) float the worst point (mm) of each move.
        toolpath: the job (for layer numbers).
        what: the name of the colliding part or limit, or (M,) names per entry (a run is
            then named after its worst entry).
        unit: "mm" or "deg".
        gap: moves whose indices differ by at most this belong to one run (`count` counts
            the violating moves only).

    Returns:
        One :class:`Violation` per run, worst point and amount of the run, in toolpath order.
    """
    moves = np.asarray(moves, dtype=np.int64)
    if moves.size == 0:
        return []
    amounts = np.asarray(amounts, dtype=float)
    where = np.asarray(where, dtype=float).reshape(-1, 3)
    order = np.lexsort((-amounts, moves))
    moves, amounts, where = moves[order], amounts[order], where[order]
    names = [what] * len(moves) if isinstance(what, str) else [what[i] for i in order]
    if toolpath.n_moves:
        layers = toolpath.layer[np.clip(moves, 0, toolpath.n_moves - 1)].astype(np.int64)
    else:
        layers = np.full(moves.shape, -1, dtype=np.int64)
    new_run = np.ones(moves.shape, dtype=bool)
    new_run[1:] = (np.diff(moves) > gap) | (np.diff(layers) != 0)
    run_id = np.cumsum(new_run) - 1
    starts = np.flatnonzero(new_run)
    n_runs = starts.size
    # worst entry of each run: sort by (run, -amount) and take the first of each run
    worst_order = np.lexsort((-amounts, run_id))
    first_of_run = np.flatnonzero(np.r_[True, np.diff(run_id[worst_order]) != 0])
    worst = worst_order[first_of_run]
    # count distinct moves per run
    distinct = np.r_[True, np.diff(moves) != 0]
    counts = np.bincount(run_id, weights=distinct.astype(float), minlength=n_runs).astype(int)
    return [
        Violation(int(layers[s]), float(where[w, 0]), float(where[w, 1]), float(where[w, 2]),
                  names[w], float(amounts[w]), unit, int(moves[s]), int(c))
        for s, w, c in zip(starts, worst, counts, strict=True)
    ]
