"""`camber plan MODEL -o plan.png`: the pre-planning picture of a part and its layer surfaces.

Exit codes: 0 drawn (also when the check finds violations: they are marked on the picture and
listed), 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .slice import add_slicing_options


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `plan` to the CLI."""
    p = sub.add_parser(
        "plan", parents=[common], help="draw the part with its layer surfaces and a layer's path",
        description="Slice MODEL (without writing G-code) and draw side views with some layer "
                    "surfaces through the part, a top view with the toolpath of layer K, and "
                    "every clearance or reach violation, to a PNG file.",
    )
    add_slicing_options(p)
    p.add_argument("--layer", type=int, default=None, metavar="K",
                   help="layer whose toolpath the top view shows (default: the middle one)")
    p.add_argument("-o", "--output", required=True, metavar="plan.png", help="PNG to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Slice, check and draw; returns the exit code."""
    from camber.slicer.pipeline import slice_model
    from camber.slicer.plan import render_plan

    from .slice import _check_writable, profile_and_settings

    profile, settings = profile_and_settings(args)
    _check_writable(args.output, "picture")
    if args.layer is not None and args.layer < 0:
        from ..errors import CamberError

        raise CamberError(f"--layer must be >= 0 (got {args.layer})")
    result = slice_model(args.model, profile, settings)
    info = render_plan(result, args.output, args.layer)
    report = result.report
    state = "printable" if report.ok else f"NOT printable, {len(report.violations)} violations"
    print(f"wrote {args.output}: {info['layers']} layers, surface {result.surface.spec()}, "
          f"layer {info['layer']} shown, {state}")
    for line in report.lines(10):
        print(f"  {line}")
    for w in result.warnings:
        print(f"warning: {args.model}: {w}", file=sys.stderr)
    return 0
