"""`--surface auto`: choose the quadratic slicing surface for a part.

1. Fit S = A (x - x0)^2 + B (y - y0)^2 (+ a constant) to the part's top (its upward-facing
   facets as seen from above, :func:`top_surface`) by area-weighted least squares (linear in
   A, B, -2 A x0, -2 B y0 and the constant).
2. Scale the curvature (A, B) down by the smallest amount for which the head clears: the
   closed-form bound of :func:`camber.slicer.clearance.closed_form_bound` (surface slope at
   every point of the part's footprint against the head's underside; the total rise of the
   surface against the gantry height).
3. Report the chosen surface and how far the top layer lies from the part's true top surface,
   against planar slicing's stair-step error.

Units: mm; A, B in 1/mm.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .head import HeadModel
from .profile import Profile
from .surfaces import Planar, Quadratic, Surface

if TYPE_CHECKING:
    from .mesh import PlacedMesh

FloatArray = NDArray[np.float64]

#: Facets whose normal is within this angle of vertical (degrees) make up the "top".
TOP_MAX_ANGLE_DEG = 70.0


def top_surface(vertices: FloatArray, faces: NDArray[np.int64],
                max_angle_deg: float = TOP_MAX_ANGLE_DEG,
                max_samples: int = 300_000) -> tuple[FloatArray, FloatArray]:
    """Sample points of the part's top surface and the XY area each stands for.

    Every facet is sampled (at random, uniformly, in proportion to its area projected on XY);
    the highest sample in a cell of the view (about a dozen samples of a facet across it) is
    what a view from above sees. The top is the
    samples of upward-facing facets (normal within `max_angle_deg` of +z) that lie at that
    height (within what the slope allows across a cell): the tops of raised letters on a side
    face, or any upward face with material above it, are not the top.

    Returns:
        (P, 3) sample points (mm) and (P,) weights: XY area (mm^2) per sample.
    """
    tri = vertices[faces]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(n, axis=1)
    a_xy = 0.5 * np.abs(n[:, 2])
    nz = np.divide(n[:, 2], area2, out=np.zeros(len(n)), where=area2 > 0)
    lo = vertices[:, :2].min(axis=0)
    span = np.maximum(vertices[:, :2].max(axis=0) - lo, 1e-6)
    total_xy = float(a_xy.sum())
    if not total_xy > 0:
        return np.zeros((0, 3)), np.zeros(0)
    cell = max(math.sqrt(2.0 * total_xy / max_samples), 0.1, float(span.max()) / 4000)
    m = np.where(a_xy > 0, np.maximum(np.ceil(2.0 * a_xy / (cell * cell)), 1), 0)
    m = m.astype(np.int64)
    owner = np.repeat(np.arange(len(tri)), m)
    rng = np.random.default_rng(0)
    u, v = rng.random(owner.size), rng.random(owner.size)
    fold = u + v > 1.0
    u, v = np.where(fold, 1.0 - u, u), np.where(fold, 1.0 - v, v)
    t = tri[owner]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    view = 2.5 * cell  # the view's cells: about 12 samples of each facet over a cell
    nx, ny = int(span[0] / view) + 2, int(span[1] / view) + 2
    ij = np.floor((pts[:, :2] - lo) / view).astype(np.int64)
    flat = ij[:, 0] * ny + ij[:, 1]
    top = np.full(nx * ny, -np.inf)
    np.maximum.at(top, flat, pts[:, 2])
    slack = view * math.sqrt(2.0) * math.tan(math.radians(max_angle_deg)) + 1e-3
    up = nz[owner] >= math.cos(math.radians(max_angle_deg))
    seen = up & (pts[:, 2] >= top[flat] - slack)
    weights = (a_xy / np.maximum(m, 1))[owner]
    return pts[seen], weights[seen]


def fit_quadratic(pts: FloatArray, w: FloatArray, centre: FloatArray,
                  lo: FloatArray, hi: FloatArray) -> tuple[Quadratic, float]:
    """Area-weighted least-squares fit of z = A (x-x0)^2 + B (y-y0)^2 + C to points (P, 3).

    x0, y0 are kept within the XY box [lo, hi]; where a curvature is negligible its vertex
    is the box centre. Returns the surface and the weighted RMS residual (mm).
    """
    x = pts[:, 0] - centre[0]
    y = pts[:, 1] - centre[1]
    z = pts[:, 2]
    sw = np.sqrt(w / w.sum())
    design = np.column_stack([x * x, y * y, x, y, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(design * sw[:, None], z * sw, rcond=None)
    a, b, d, e, _ = (float(c) for c in coef)
    half = 0.5 * (np.asarray(hi) - np.asarray(lo))
    x0 = float(np.clip(-d / (2 * a), -half[0], half[0])) if abs(a) > 1e-9 else 0.0
    y0 = float(np.clip(-e / (2 * b), -half[1], half[1])) if abs(b) > 1e-9 else 0.0
    # refit with the vertex fixed (after any clipping): linear in A, B, C
    xs, ys = x - x0, y - y0
    design2 = np.column_stack([xs * xs, ys * ys, np.ones_like(x)])
    coef2, *_ = np.linalg.lstsq(design2 * sw[:, None], z * sw, rcond=None)
    a, b = float(coef2[0]), float(coef2[1])
    resid = design2 @ coef2 - z
    rms = float(np.sqrt(np.sum(w * resid * resid) / w.sum()))
    return Quadratic(a, b, float(centre[0] + x0), float(centre[1] + y0)), rms


def head_clears(surface: Surface, footprint: FloatArray, head: HeadModel,
                tolerance: float) -> bool:
    """Whether the closed-form bound clears every footprint point (M, 2) for layers parallel
    to `surface` (and the surface's rise over the footprint stays under the gantry)."""
    from .clearance import upward_curvature

    gx, gy = surface.gradient(footprint[:, 0], footprint[:, 1])
    slope = np.hypot(gx, gy)
    k = upward_curvature(surface)
    rs, us = head.breakpoints()
    bound = (slope[:, None] * rs[None, :] + 0.5 * k * rs[None, :] ** 2 - us[None, :]).max()
    if bound > tolerance:
        return False
    if head.gantry is not None:
        s = surface.height(footprint[:, 0], footprint[:, 1])
        if float(s.max() - s.min()) > head.gantry + tolerance:
            return False
    return True


def _printed_deviation(g: FloatArray, lo: float | FloatArray, h: float) -> FloatArray:
    """(..., P) true top minus printed top, z - S units (mm), for layers c_k = lo + h (k + 1)
    (`lo` broadcast against g): the printed top is the highest layer whose mid-surface
    c_k - h/2 lies under the true top."""
    k = np.floor((g - lo) / h - 0.5 + 1e-9)
    return np.asarray(g - (lo + h * (np.maximum(k, 0) + 1.0)), dtype=float)


def top_deviation(pts: FloatArray, w: FloatArray, sheared_all: FloatArray,
                  surface: Surface, layer_height: float, phases: int = 50) -> dict[str, float]:
    """How far the printed top lies from the true top at the samples (mm).

    Layers are z = S + c_k with c_k = min(z - S) + h (k + 1) over the part (as the slicer makes
    them); at a top point the highest layer whose mid-surface c_k - h/2 lies in the part is
    the printed top. Returns (mm unless said):

    - ``rms_mm``, ``max_mm``: area-weighted RMS and largest |deviation| with those layers;
    - ``best_phase_rms_mm``: the RMS with the layers shifted by the best fraction of a layer
      (``best_phase_mm``): the stair-step error of the surface family itself, free of where
      the layers happen to fall (a top parallel to the layers can then be hit exactly);
    - ``steps``: how many layer steps the top spans (the range of z - S over it, over h).
    """
    h = layer_height
    lo = float(sheared_all.min())
    g = pts[:, 2] - surface.height(pts[:, 0], pts[:, 1])
    ww = w / w.sum()
    dev = _printed_deviation(g, lo, h)
    stride = max(1, len(g) // 20000)  # the phase scan on at most ~20k samples
    gs, ws = g[::stride], ww[::stride] / ww[::stride].sum()
    shift: FloatArray = np.arange(phases, dtype=float)[:, None] * (h / phases)
    dev_p = _printed_deviation(gs[None, :], lo - shift, h)  # (phases, P)
    rms_p = np.sqrt((ws[None, :] * dev_p * dev_p).sum(axis=1))
    best = int(np.argmin(rms_p))
    return {
        "rms_mm": float(np.sqrt(np.sum(ww * dev * dev))),
        "max_mm": float(np.abs(dev).max()),
        "best_phase_rms_mm": float(rms_p[best]),
        "best_phase_mm": float(-shift[best, 0]),
        "steps": float((g.max() - g.min()) / h),
    }


def auto_surface(placed: PlacedMesh, profile: Profile, layer_height: float,
                 tolerance: float = 0.05) -> tuple[Surface, dict[str, Any]]:
    """Fit the quadratic surface to the part's top and flatten it until the head clears.

    Args:
        placed: the part on the bed (mm).
        profile: the machine (its head geometry).
        layer_height: h (mm), for the deviation figures.
        tolerance: clearance tolerance (mm), as the check uses.

    Returns:
        The surface (a :class:`Quadratic`, or :class:`Planar` when the part has no usable
        top or the flattened fit follows it no better than planar layers: ``reason`` says
        so) and a dict: ``spec`` (the `--surface` text, x0/y0 relative to the part's
        centre), ``fitted`` (A, B, x0, y0 before flattening, rms_mm), ``scale`` (the factor
        applied to A and B), ``top_deviation`` and ``planar_top_deviation`` (see
        :func:`top_deviation`), ``factor`` (planar's stair-step error over auto's: the ratio of
        their ``best_phase_rms_mm``) and ``steps_factor`` (the ratio of their ``steps``).
    """
    verts = np.asarray(placed.vertices, dtype=float)
    faces = np.asarray(placed.faces, dtype=np.int64)
    centre = np.asarray(placed.centre_xy, dtype=float)
    lo, hi = verts[:, :2].min(axis=0), verts[:, :2].max(axis=0)
    pts, w = top_surface(verts, faces)
    planar: Surface = Planar()
    if len(pts) == 0 or not w.sum() > 0:
        return planar, {"spec": "planar", "reason": "no upward-facing facets"}
    fitted, rms = fit_quadratic(pts, w, centre, lo, hi)
    head = HeadModel.from_profile(profile)
    footprint = np.vstack([verts[:, :2], pts[:, :2]])

    def scaled(s: float) -> Quadratic:
        return Quadratic(s * fitted.A, s * fitted.B, fitted.x0, fitted.y0)

    scale = 1.0
    margin = 0.5 * tolerance  # leave half the tolerance for the toolpath's own rounding
    if not head_clears(fitted, footprint, head, margin):
        low, high = 0.0, 1.0  # bisect the largest scale that clears (0 = planar clears)
        for _ in range(40):
            mid = 0.5 * (low + high)
            if head_clears(scaled(mid), footprint, head, margin):
                low = mid
            else:
                high = mid
        scale = low
    chosen = scaled(scale)
    surface: Surface = chosen if scale > 0 else planar

    def dev(s: Surface) -> dict[str, float]:
        sheared = verts[:, 2] - s.height(verts[:, 0], verts[:, 1])
        return top_deviation(pts, w, sheared, s, layer_height)

    d_auto, d_planar = dev(surface), dev(planar)
    better = d_auto["best_phase_rms_mm"] < d_planar["best_phase_rms_mm"]
    if not better:  # a curved surface that does not follow the top better is no use
        surface, d_auto = planar, d_planar
    rel_x0, rel_y0 = chosen.x0 - centre[0], chosen.y0 - centre[1]
    spec = (f"quadratic:A={chosen.A:.6g},B={chosen.B:.6g},x0={rel_x0:.4g},y0={rel_y0:.4g}"
            if scale > 0 and better else "planar")
    info: dict[str, Any] = {
        "spec": spec,
        "fitted": {"A": fitted.A, "B": fitted.B, "x0": fitted.x0 - centre[0],
                   "y0": fitted.y0 - centre[1], "rms_mm": rms},
        "scale": scale,
        "max_slope_deg": float(np.degrees(np.arctan(np.hypot(
            *surface.gradient(footprint[:, 0], footprint[:, 1])).max()))),
        "head_slope_limit_deg": head.uniform_slope_limit_deg(tolerance),
        "top_deviation": d_auto,
        "planar_top_deviation": d_planar,
        "factor": d_planar["best_phase_rms_mm"] / max(d_auto["best_phase_rms_mm"], 1e-6),
        "steps_factor": d_planar["steps"] / max(d_auto["steps"], 1e-6),
    }
    if not better:
        info["factor"] = info["steps_factor"] = 1.0
        info["reason"] = ("the fitted surface, flattened for the head, follows the top no "
                          "better than planar layers")
    return surface, info
