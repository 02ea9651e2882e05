"""The slicing pipeline: mesh file in, checked toolpath and G-code out.

Stages (pure, named): load & repair -> place -> surface -> layers -> 2-D paths -> lift ->
flow -> travel -> feeds and time estimate -> clearance & reach check. :func:`slice_model` runs
them all; :func:`write_gcode` writes the result.

Units: mm, mm/s, s.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from .errors import SlicerInputError
from .profile import Profile
from .surfaces import Surface
from .toolpath import Toolpath

if TYPE_CHECKING:
    from .clearance import CheckReport
    from .layers import Layer
    from .mesh import PlacedMesh

Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class SliceSettings:
    """What the user chooses (None: the profile's value).

    Attributes:
        surface: `planar`, `auto` or `quadratic:A=..,B=..[,x0=..][,y0=..]`.
        layer_height: h in mm (profile's when None).
        perimeters: number of walls.
        infill: sparse infill density, 0..1 (1 = solid).
        top_layers, bottom_layers: solid skin layers at the part's top and bottom.
        bead_model: "volumetric" (default) or the paper's "ellipse".
        line_width: mm (profile's effective line width when None).
        tolerance: chord tolerance of the lifted path (mm).
        comb_max: longest travel within a layer that follows the surface unretracted (mm).
    """

    surface: str = "planar"
    layer_height: float | None = None
    perimeters: int = 2
    infill: float = 0.2
    top_layers: int = 4
    bottom_layers: int = 3
    bead_model: Literal["volumetric", "ellipse"] = "volumetric"
    line_width: float | None = None
    tolerance: float = 0.01
    comb_max: float = 3.0


@dataclass
class SliceResult:
    """Everything a slice produced.

    Attributes:
        placed: the part on the bed.
        surface: the placed slicing surface.
        layers: the layers (offset c_k and XY region each).
        toolpath: the whole job.
        report: the clearance and reach check.
        stats: layers, extrusion_moves, travel_moves, retractions, filament_mm, filament_mm3,
            part_volume_mm3, est_time_s, max_slope_deg, ... (JSON types).
        profile, settings: what it was sliced with.
        move_times: (N-1,) estimated seconds per move.
        surface_info: what `auto` fitted (empty otherwise).
        warnings: repairs and other notes for the user.
        stage_times: seconds per stage.
    """

    placed: PlacedMesh
    surface: Surface
    layers: list[Layer]
    toolpath: Toolpath
    report: CheckReport
    stats: dict[str, Any]
    profile: Profile
    settings: SliceSettings
    move_times: NDArray[np.float64]
    surface_info: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    stage_times: dict[str, float] = field(default_factory=dict)


def validate(settings: SliceSettings, profile: Profile) -> float:
    """Check the settings (SlicerInputError on a bad one); returns the layer height (mm)."""
    h = profile.layer_height if settings.layer_height is None else settings.layer_height
    if not np.isfinite(h) or h <= 0:
        raise SlicerInputError(f"layer height must be > 0 mm (got {h:g})")
    if h > profile.nozzle_diameter:
        raise SlicerInputError(f"layer height {h:g} mm is more than the nozzle diameter "
                               f"({profile.nozzle_diameter:g} mm)")
    if settings.perimeters < 0 or settings.perimeters > 50:
        raise SlicerInputError(f"perimeters must be 0..50 (got {settings.perimeters})")
    if not (0.0 <= settings.infill <= 1.0):
        raise SlicerInputError(f"infill must be a fraction 0..1 (got {settings.infill:g})")
    if settings.top_layers < 0 or settings.bottom_layers < 0:
        raise SlicerInputError("top and bottom layers must be >= 0")
    if settings.line_width is not None and not settings.line_width > 0:
        raise SlicerInputError("line width must be > 0 mm")
    if (settings.perimeters == 0 and settings.infill == 0 and settings.top_layers == 0
            and settings.bottom_layers == 0):
        raise SlicerInputError("nothing to print with no perimeters, no infill and no skins")
    if not settings.tolerance > 0:
        raise SlicerInputError("tolerance must be > 0 mm")
    return float(h)


def slice_model(path: str | Path, profile: Profile, settings: SliceSettings,
                progress: Progress | None = None) -> SliceResult:
    """Slice the mesh file at ``path`` for ``profile`` (SlicerInputError on bad input)."""
    from .flow import extrusion, feed_rates, on_bed
    from .layers import slice_layers
    from .lift import lift
    from .mesh import load_mesh, place
    from .surfaces import parse_surface, slope_deg
    from .toolpath import MoveKind
    from .toolpaths import PathSettings, plan_layers
    from .travel import plan_travels

    def report(stage: str, fraction: float) -> None:
        if progress is not None:
            progress(stage, fraction)

    h = validate(settings, profile)
    spec = parse_surface(settings.surface)
    times: dict[str, float] = {}
    t0 = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        times[name] = round(now - t0, 4)
        t0 = now

    report("loading", 0.0)
    loaded = load_mesh(path)
    placed = place(loaded, profile)
    lap("load")
    surface_info: dict[str, Any] = {}
    if spec.family == "auto":
        from .fit import auto_surface

        report("fitting surface", 0.05)
        surface, surface_info = auto_surface(placed, profile, h)
    else:
        surface = spec.place(float(placed.centre_xy[0]), float(placed.centre_xy[1]))
    lap("surface")
    report("layers", 0.1)
    warnings: list[str] = []
    layers = slice_layers(placed, surface, h)
    warnings.extend(placed.warnings)
    lap("layers")
    if not layers or all(layer.region.is_empty for layer in layers):
        raise SlicerInputError("nothing to print: the part has no layers at this layer height",
                               str(path))
    report("toolpaths", 0.35)
    w = settings.line_width if settings.line_width is not None else profile.effective_line_width
    paths = plan_layers([layer.region for layer in layers],
                        PathSettings(w, settings.perimeters, settings.infill,
                                     settings.top_layers, settings.bottom_layers))
    # a top layer with nothing to print (a sliver above the part's highest point) is no layer
    while len(paths) > 1 and paths[-1].empty:
        paths.pop()
        layers = layers[:-1]
    lap("toolpaths")
    report("lifting", 0.6)
    offsets = np.array([layer.offset for layer in layers], dtype=float)
    lifted = lift(paths, offsets, surface, settings.tolerance, settings.comb_max)
    if len(lifted.points) < 2:
        raise SlicerInputError("nothing to print: the part is nowhere wider than about one "
                               f"line width ({w:g} mm)", str(path))
    lap("lift")
    e = extrusion(lifted.points, lifted.kind, lifted.layer, offsets, surface, line_width=w,
                  layer_height=h, filament_diameter=profile.filament_diameter,
                  bed_z=profile.bed_z, model=settings.bead_model)
    lap("flow")
    planned = plan_travels(lifted, e, surface, z_hop=profile.retraction.z_hop,
                           retract_length=profile.retraction.length,
                           z_max=profile.build_volume.z.max)
    mid = 0.5 * (planned.points[:-1, :2] + planned.points[1:, :2])
    bed = on_bed(surface, mid, np.maximum(planned.layer, 0), offsets, h, profile.bed_z)
    feed = feed_rates(planned.kind, planned.layer, profile.speeds, profile.retraction.speed,
                      planned.vertical, bed)
    toolpath = Toolpath(planned.points, planned.kind, planned.layer, planned.e, feed, offsets)
    lap("travel")
    report("estimating", 0.75)
    from .estimate import move_times

    extruding = toolpath.extruding
    accel = np.where(extruding, profile.acceleration.print, profile.acceleration.travel)
    mt = move_times(toolpath.points, toolpath.feed, toolpath.e, accel)
    lap("estimate")
    report("clearance check", 0.8)
    from .clearance import check_toolpath

    check = check_toolpath(toolpath, profile, surface)
    lap("clearance")
    ext_pts = toolpath.points[1:][extruding]
    area_f = np.pi * (profile.filament_diameter / 2.0) ** 2
    fil = float(toolpath.e[extruding].sum())
    stats: dict[str, Any] = {
        "layers": len(layers),
        "extrusion_moves": int(extruding.sum()),
        "travel_moves": int((toolpath.kind == MoveKind.TRAVEL).sum()),
        "retractions": int((toolpath.kind == MoveKind.RETRACT).sum()),
        "filament_mm": round(fil, 3),
        "filament_mm3": round(fil * area_f, 3),
        "part_volume_mm3": round(float(placed.volume), 3),
        "est_time_s": round(float(mt.sum()), 1),
        "max_slope_deg": round(float(slope_deg(surface, ext_pts[:, 0], ext_pts[:, 1]).max()), 3)
        if len(ext_pts) else 0.0,
        "layer_height": h,
        "line_width": w,
        "surface": surface.spec(),
        "z_top": round(float(toolpath.points[:, 2].max()), 3),
        "violations": len(check.violations),
    }
    report("done", 1.0)
    return SliceResult(placed, surface, layers, toolpath, check, stats, profile, settings, mt,
                       surface_info, warnings, times)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("camber")
    except PackageNotFoundError:
        return "0+unknown"


def gcode_bytes(result: SliceResult, forced: bool = False) -> bytes:
    """The G-code of a slice (see ``camber.slicer.gcode``)."""
    from .gcode import render

    prof = result.profile
    vol = prof.build_volume
    placed = result.placed
    settings = asdict(result.settings)
    settings["layer_height"] = result.stats["layer_height"]
    settings["line_width"] = result.stats["line_width"]
    header = [
        f"Generated with camber {_version()}",
        f"camber profile: {prof.name}",
        f"camber surface: {result.surface.spec()}",
        f"camber placement: part {placed.path or '(no file)'}, XY bbox centre at "
        f"({placed.centre_xy[0]:g}, {placed.centre_xy[1]:g}), lowest point at z={prof.bed_z:g}; "
        f"bbox {np.round(placed.bbox, 3).tolist()}",
        f"camber settings: {json.dumps(settings, sort_keys=True)}",
        f"camber stats: {json.dumps(result.stats, sort_keys=True)}",
        "camber extrusion: relative E (M83), absolute XYZ (G90)",
    ]
    if result.surface_info:
        header.append(f"camber auto surface: {json.dumps(result.surface_info, default=str)}")
    if forced and not result.report.ok:
        header.append(f"camber FORCED: written despite {len(result.report.violations)} clearance "
                      "or reach violations (--force); first: "
                      f"{result.report.violations[0].line()}")
    for w in result.warnings:
        header.append(f"camber warning: {w}")
    values = {
        "hotend_temp": f"{prof.temperatures.hotend:g}", "bed_temp": f"{prof.temperatures.bed:g}",
        "x_min": f"{vol.x.min:g}", "x_max": f"{vol.x.max:g}",
        "y_min": f"{vol.y.min:g}", "y_max": f"{vol.y.max:g}",
        "z_min": f"{vol.z.min:g}", "z_max": f"{vol.z.max:g}",
        "bed_z": f"{prof.bed_z:g}", "z_top": f"{result.stats['z_top']:g}",
        "layer_count": str(result.stats["layers"]),
        "layer_height": f"{result.stats['layer_height']:g}",
    }
    return render(result.toolpath, prof, header=header, move_times=result.move_times,
                  template_values=values)


def write_gcode(result: SliceResult, out: str | Path, forced: bool = False) -> None:
    """Write the G-code of ``result`` to ``out``; ``forced`` notes ignored violations."""
    data = gcode_bytes(result, forced)
    target = Path(out)
    part = target.with_name(target.name + ".part")
    try:
        part.write_bytes(data)  # then renamed: a reader never sees half a file
        part.replace(target)
    except OSError as err:
        with contextlib.suppress(OSError):
            part.unlink(missing_ok=True)
        raise SlicerInputError(f"cannot write: {err.strerror or err}", str(out)) from None
