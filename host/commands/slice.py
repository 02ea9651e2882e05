"""`camber slice MODEL -o OUT.gcode`: slice a mesh on a (non-)planar surface into checked G-code.

Exit codes: 0 written, 2 bad input (one line on stderr), 3 clearance or reach violations (no
G-code written, the report on stderr) unless ``--force``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..errors import CamberError


def add_slicing_options(p: argparse.ArgumentParser) -> None:
    """The options `slice` and `plan` share: profile, surface, layer height."""
    p.add_argument("model", metavar="MODEL", help="mesh file (STL binary/ASCII, OBJ, 3MF; mm)")
    p.add_argument("--profile", default="marlin-generic", metavar="P",
                   help="firmware profile name or path (default: marlin-generic)")
    p.add_argument("--surface", default="planar", metavar="SPEC",
                   help="planar (default), auto, or quadratic:A=<a>,B=<b>[,x0=<mm>][,y0=<mm>] "
                        "(x0, y0 from the part's XY bbox centre)")
    p.add_argument("--layer-height", type=float, default=None, metavar="MM",
                   help="layer height in mm (default: the profile's)")


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `slice` to the CLI."""
    p = sub.add_parser(
        "slice", parents=[common], help="slice a mesh into non-planar G-code",
        description="Slice MODEL on a planar or curved surface into Marlin G-code, after a "
                    "clearance and reach check (exit 3 on violations unless --force).",
    )
    add_slicing_options(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.gcode", help="G-code to write")
    p.add_argument("--perimeters", type=int, default=2, metavar="N", help="walls (default 2)")
    p.add_argument("--top-layers", type=int, default=4, metavar="N",
                   help="solid layers under the top (default 4)")
    p.add_argument("--bottom-layers", type=int, default=3, metavar="N",
                   help="solid layers over the bottom (default 3)")
    p.add_argument("--infill", type=float, default=0.2, metavar="F",
                   help="infill density 0..1 (default 0.2; 1 = solid)")
    p.add_argument("--bead-model", choices=["volumetric", "ellipse"], default="volumetric",
                   help="flow model: volumetric (default) or the paper's ellipse")
    p.add_argument("--stats", metavar="FILE.json", default=None,
                   help="write statistics as JSON")
    p.add_argument("--force", action="store_true",
                   help="write the G-code despite clearance violations (noted in its header)")
    p.set_defaults(func=run)


def _check_writable(path: str, what: str) -> None:
    parent = Path(path).expanduser().resolve().parent
    if not parent.is_dir():
        raise CamberError(f"cannot write {what}: no such directory {parent}", path)
    if Path(path).is_dir():
        raise CamberError(f"cannot write {what}: is a directory", path)


class _Bar:
    """A rich progress bar on stderr, shown only on a TTY and only once the mesh has loaded."""

    def __init__(self) -> None:
        self.progress: Any = None
        self.task: Any = None

    def __call__(self, stage: str, fraction: float) -> None:
        if stage in ("loading", "fitting surface") or not sys.stderr.isatty():
            return
        if self.progress is None:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.progress = Progress(TextColumn("{task.description:16s}"), BarColumn(),
                                     TimeElapsedColumn(), console=Console(stderr=True),
                                     transient=True)
            self.progress.start()
            self.task = self.progress.add_task(stage, total=1.0)
        self.progress.update(self.task, completed=fraction, description=stage)

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None


def settings_from(args: argparse.Namespace) -> Any:
    """SliceSettings from parsed arguments (those a command does not have keep defaults)."""
    from camber.slicer.pipeline import SliceSettings

    return SliceSettings(
        surface=args.surface, layer_height=args.layer_height,
        perimeters=getattr(args, "perimeters", 2), infill=getattr(args, "infill", 0.2),
        top_layers=getattr(args, "top_layers", 4), bottom_layers=getattr(args, "bottom_layers", 3),
        bead_model=getattr(args, "bead_model", "volumetric"),
    )


def profile_and_settings(args: argparse.Namespace) -> tuple[Any, Any]:
    """The profile and validated SliceSettings of a slicing command (`slice`, `check`, `plan`);
    bad values raise the one-line input errors before any work starts."""
    from camber.slicer.pipeline import validate
    from camber.slicer.surfaces import parse_surface

    from .. import profiles

    profile = profiles.load(args.profile)
    settings = settings_from(args)
    parse_surface(settings.surface)
    validate(settings, profile)
    return profile, settings


def run(args: argparse.Namespace) -> int:
    """Slice, check, write; returns the exit code."""
    from camber.slicer.pipeline import slice_model, write_gcode

    profile, settings = profile_and_settings(args)
    _check_writable(args.output, "G-code")
    if args.stats:
        _check_writable(args.stats, "statistics")
    bar = _Bar()
    try:
        result = slice_model(args.model, profile, settings, progress=bar)
    finally:
        bar.stop()
    report = result.report
    if not report.ok and not args.force:
        print(f"error: {args.model}: not printable on {profile.name} with surface "
              f"{result.surface.spec()}: {len(report.violations)} clearance or reach "
              f"violations (no G-code written; --force writes it anyway)", file=sys.stderr)
        for line in report.lines():
            print(f"  {line}", file=sys.stderr)
        _write_stats(args, result, forced=False, written=False)
        return 3
    write_gcode(result, args.output, forced=args.force)
    _write_stats(args, result, forced=args.force and not report.ok, written=True)
    for w in result.warnings:
        print(f"warning: {args.model}: {w}", file=sys.stderr)
    if not report.ok:
        print(f"warning: {args.model}: written despite {len(report.violations)} violations "
              f"(--force)", file=sys.stderr)
    s = result.stats
    hours, rest = divmod(round(float(s["est_time_s"])), 3600)
    print(f"wrote {args.output}: {s['layers']} layers, {s['filament_mm'] / 1000:.2f} m filament "
          f"({s['filament_mm3'] / 1000:.1f} cm3), estimated {hours} h {rest // 60:02d} min, "
          f"surface {s['surface']}, max slope {s['max_slope_deg']:.1f} deg")
    return 0


def _write_stats(args: argparse.Namespace, result: Any, forced: bool, written: bool) -> None:
    if not args.stats:
        return
    data = dict(result.stats)
    data["gcode_written"] = written
    data["forced"] = forced
    data["clearance"] = result.report.to_json()
    data["stage_times_s"] = result.stage_times
    if result.surface_info:
        data["auto_surface"] = result.surface_info
    data["warnings"] = list(result.warnings)
    try:
        Path(args.stats).write_text(json.dumps(data, indent=2, default=str) + "\n")
    except OSError as err:
        raise CamberError(f"cannot write statistics: {err.strerror or err}", args.stats) from None
