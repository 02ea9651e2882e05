"""`camber check MODEL`: slice in memory and report every head collision and reach violation.

Exit codes: 0 printable, 3 not printable (clearance or reach), 2 bad input (one line).
`--json` prints `{"ok", "printable", "model", "profile", "surface", "violations": [...],
"summary": {...}, "auto_surface": {...}?}` on stdout instead of the text report.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from .slice import add_slicing_options


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `check` to the CLI."""
    p = sub.add_parser(
        "check", parents=[common], help="check a model for head collisions and reach",
        description="Slice MODEL (nothing is written) and check every move against the head's "
                    "shape, the material printed before it, the build volume and, for arms, "
                    "the joint limits. Exit 0 printable, 3 not printable, 2 bad input.",
    )
    add_slicing_options(p)
    p.add_argument("--json", action="store_true",
                   help="print the violations and a summary as JSON")
    p.add_argument("--limit", type=int, default=20, metavar="N",
                   help="violation records to print in the text report (default 20)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Slice and check; returns 0 (printable) or 3 (not printable)."""
    from camber.slicer.pipeline import slice_model

    from .slice import profile_and_settings

    profile, settings = profile_and_settings(args)
    result = slice_model(args.model, profile, settings)
    report = result.report
    summary = dict(report.summary)
    times = result.stage_times
    slice_s = sum(v for k, v in times.items() if k != "clearance")
    summary["slice_time_s"] = round(slice_s, 3)
    summary["layers"] = result.stats.get("layers", summary.get("layers"))
    if args.json:
        data: dict[str, Any] = {
            "ok": report.ok, "printable": report.ok, "model": str(args.model),
            "profile": profile.name, "surface": result.surface.spec(),
            "violations": [v.to_json() for v in report.violations], "summary": summary,
        }
        if result.surface_info:
            data["auto_surface"] = result.surface_info
        print(json.dumps(data, indent=2, default=str))
        return 0 if report.ok else 3
    if result.surface_info:
        _print_auto(result.surface_info)
    verdict = "printable" if report.ok else "NOT printable"
    print(f"{args.model}: {verdict} on {profile.name} with surface {result.surface.spec()} "
          f"({summary.get('layers', 0)} layers, {summary.get('moves', 0)} moves; "
          f"head clears uniform slopes up to {summary.get('head_slope_limit_deg', 0):.1f} deg, "
          f"surface max {summary.get('max_slope_deg', 0.0):.1f} deg)")
    if not report.ok:
        print(f"{len(report.violations)} violations (runs of adjacent moves merged):")
        for line in report.lines(limit=max(args.limit, 1)):
            print(f"  {line}")
    for w in result.warnings:
        print(f"warning: {args.model}: {w}", file=sys.stderr)
    return 0 if report.ok else 3


def _print_auto(info: dict[str, Any]) -> None:
    """The chosen surface and its top-layer deviation against planar slicing."""
    fitted = info.get("fitted", {})
    fit = (f"fitted A={fitted.get('A', 0):.5g}, B={fitted.get('B', 0):.5g}, rms "
           f"{fitted.get('rms_mm', 0):.3f} mm")
    if info.get("reason"):
        print(f"auto surface: planar ({fit}: {info['reason']})")
        return
    print(f"auto surface: {info.get('spec')} ({fit}; curvature scaled by "
          f"{info.get('scale', 1):.3f} for the head)")
    auto, planar = info.get("top_deviation"), info.get("planar_top_deviation")
    if auto and planar:
        print(f"top layer vs true top: stair-step error {auto['best_phase_rms_mm']:.4f} mm rms "
              f"over {auto['steps']:.1f} steps (planar: {planar['best_phase_rms_mm']:.4f} mm "
              f"over {planar['steps']:.1f} steps; {info.get('factor', 0):.1f}x smaller); with "
              f"the layers as sliced {auto['rms_mm']:.4f} mm rms (planar "
              f"{planar['rms_mm']:.4f})")
