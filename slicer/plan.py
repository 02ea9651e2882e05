"""The pre-planning picture (`camber plan`): how the layer surfaces sit in the part.

Three views drawn with matplotlib's Agg backend (no display needed):

- side views in XZ and YZ: the part's silhouette, its section through the XY bbox centre, and
  a few layer surfaces z = S + c_k drawn through that section, so the curvature of the layers
  against the part's top can be judged by eye (the paper did this in MATLAB);
- top view in XY: the part's footprint, contour lines of S, and the toolpath of layer K
  coloured by kind (outer wall, inner wall, skin, infill; travels dotted).

Clearance and reach violations are marked with red crosses in all three views.

Units: mm.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import shapely
from numpy.typing import NDArray

from .errors import SlicerInputError
from .toolpath import MoveKind

if TYPE_CHECKING:
    from .pipeline import SliceResult

COLOURS = {
    MoveKind.WALL_OUTER: "#d62728",
    MoveKind.WALL_INNER: "#ff7f0e",
    MoveKind.SKIN: "#1f77b4",
    MoveKind.FILL: "#2ca02c",
}
LABELS = {MoveKind.WALL_OUTER: "outer wall", MoveKind.WALL_INNER: "inner wall",
          MoveKind.SKIN: "skin", MoveKind.FILL: "infill"}


def _section(result: SliceResult, axis: int) -> shapely.Geometry:
    """The part's section by the vertical plane through the bbox centre, normal to ``axis``
    (1: the plane y = cy, drawn in XZ; 0: x = cx, drawn in YZ), as polygons in (u, z)."""
    mesh = result.placed.mesh
    origin = np.zeros(3)
    origin[:2] = result.placed.centre_xy
    normal = np.zeros(3)
    normal[axis] = 1.0
    path = mesh.section(plane_origin=origin, plane_normal=normal)
    if path is None:
        return shapely.Polygon()
    u = 0 if axis == 1 else 1
    polys = [shapely.Polygon(loop[:, [u, 2]]) for loop in path.discrete if len(loop) >= 3]
    polys = [p if p.is_valid else p.buffer(0) for p in polys]
    out: shapely.Geometry = shapely.Polygon()
    for p in polys:  # even-odd: holes are loops inside loops
        out = out.symmetric_difference(p)
    return out


def _layer_curves(result: SliceResult, axis: int, section: shapely.Geometry,
                  count: int) -> list[tuple[int, NDArray[np.float64]]]:
    """A few layer surfaces through the section: (layer k, polyline (M, 2) in (u, z))."""
    offsets = result.toolpath.layer_offsets
    if len(offsets) == 0 or section.is_empty:
        return []
    lo, hi = result.placed.bbox[0], result.placed.bbox[1]
    u_axis = 0 if axis == 1 else 1
    u = np.linspace(lo[u_axis] - 1.0, hi[u_axis] + 1.0, 400)
    fixed = result.placed.centre_xy[axis]
    x, y = (u, np.full_like(u, fixed)) if axis == 1 else (np.full_like(u, fixed), u)
    s = result.surface.height(x, y)
    ks = np.unique(np.linspace(0, len(offsets) - 1, min(count, len(offsets))).round().astype(int))
    curves = shapely.linestrings([np.column_stack([u, s + offsets[k]]) for k in ks])
    cut = shapely.intersection(curves, section.buffer(1e-6))
    out = []
    for k, piece in zip(ks.tolist(), cut, strict=True):
        for part in shapely.get_parts(piece):
            if shapely.get_type_id(part) == 1 and not part.is_empty:
                out.append((k, np.asarray(shapely.get_coordinates(part))))
    return out


def render_plan(result: SliceResult, out: str | Path, layer: int | None = None,
                surfaces: int = 8) -> dict[str, Any]:
    """Draw the plan of ``result`` to the PNG file ``out``; returns what was drawn.

    ``layer`` is K, the layer whose toolpath the top view shows (default: the middle one);
    ``surfaces`` is how many layer surfaces the side views draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    tp = result.toolpath
    n_layers = len(tp.layer_offsets)
    k = n_layers // 2 if layer is None else layer
    if not (0 <= k < n_layers):
        raise SlicerInputError(f"layer {k} is out of range: the part has layers 0..{n_layers - 1}")
    placed = result.placed
    tri = placed.vertices[placed.faces]
    fig = plt.figure(figsize=(14, 5.5), dpi=110)
    grid = fig.add_gridspec(1, 3, width_ratios=[1.0, 1.0, 1.0])
    views = [fig.add_subplot(grid[0, i]) for i in range(3)]
    viol = result.report.violations
    vx = np.array([v.x for v in viol])
    vy = np.array([v.y for v in viol])
    vz = np.array([v.z for v in viol])
    info: dict[str, Any] = {"layer": k, "layers": n_layers, "violations": len(viol)}
    curves_drawn = 0
    for ax, axis, name in ((views[0], 1, "x"), (views[1], 0, "y")):
        u = 0 if axis == 1 else 1
        ax.add_collection(PolyCollection(cast(Any, tri[:, :, [u, 2]]), facecolors="#dddddd",
                                         edgecolors="none", antialiased=False, zorder=1))
        section = _section(result, axis)
        for poly in shapely.get_parts(section):
            if isinstance(poly, shapely.Polygon) and not poly.is_empty:
                ax.fill(*poly.exterior.xy, color="#bbbbbb", zorder=2)
                for hole in poly.interiors:
                    ax.fill(*hole.xy, color="#dddddd", zorder=2)
        curves = _layer_curves(result, axis, section, surfaces)
        n_surfaces = len({k for k, _ in curves})
        curves_drawn += n_surfaces
        for _, c in curves:
            ax.plot(c[:, 0], c[:, 1], color="#1f77b4", lw=1.0, zorder=3)
        if len(viol):
            ax.scatter(vx if axis == 1 else vy, vz, marker="x", color="red", s=30, zorder=5,
                       label=f"{len(viol)} violations")
            ax.legend(loc="upper right", fontsize=8)
        ax.set_xlabel(f"{name} (mm)")
        ax.set_ylabel("z (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        fixed = "y" if axis == 1 else "x"
        ax.set_title(f"side view: section at {fixed} = {placed.centre_xy[axis]:g}, "
                     f"{n_surfaces} layer surfaces", fontsize=9)
    top = views[2]
    top.add_collection(PolyCollection(cast(Any, tri[:, :, :2]), facecolors="#eeeeee",
                                      edgecolors="none", antialiased=False, zorder=1))
    lo, hi = placed.bbox
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 60), np.linspace(lo[1], hi[1], 60))
    gs = result.surface.height(gx, gy)
    if np.ptp(gs) > 1e-9:
        cs = top.contour(gx, gy, gs, levels=8, colors="#999999", linewidths=0.6, zorder=2)
        top.clabel(cs, fontsize=6, fmt="%.1f")
    sel = np.flatnonzero(tp.layer == k)
    segs = np.stack([tp.points[sel, :2], tp.points[sel + 1, :2]], axis=1)
    kinds = tp.kind[sel]
    for kind, colour in COLOURS.items():
        m = kinds == kind
        if m.any():
            top.add_collection(LineCollection(segs[m], colors=colour, linewidths=0.8, zorder=3,
                                              label=LABELS[kind]))
    m = kinds == MoveKind.TRAVEL
    if m.any():
        top.add_collection(LineCollection(segs[m], colors="#888888", linewidths=0.4,
                                          linestyles="dotted", zorder=3, label="travel"))
    if len(viol):
        top.scatter(vx, vy, marker="x", color="red", s=30, zorder=5, label="violation")
    top.legend(loc="upper right", fontsize=7)
    top.set_xlabel("x (mm)")
    top.set_ylabel("y (mm)")
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    top.set_title(f"top view: toolpath of layer {k} of {n_layers}", fontsize=9)
    status = "printable" if result.report.ok else f"NOT printable: {len(viol)} violations"
    fig.suptitle(f"{Path(placed.path).name or 'part'}: surface {result.surface.spec()}, "
                 f"h {result.stats['layer_height']:g} mm, max slope "
                 f"{result.stats['max_slope_deg']:.1f} deg, {status}", fontsize=11)
    fig.tight_layout()
    try:
        fig.savefig(out, format="png")
    except OSError as err:
        raise SlicerInputError(f"cannot write: {err.strerror or err}", str(out)) from None
    finally:
        plt.close(fig)
    info["surface_curves"] = curves_drawn
    info["toolpath_moves"] = len(sel)
    return info
