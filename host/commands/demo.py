"""`camber demo`: simulator + daemon + dashboard, printing a sample non-planar part."""

from __future__ import annotations

import argparse
from typing import Any

DEFAULT_TIME_SCALE = 0.1  # the simulator's; the sample part then prints in about a minute


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `demo` to the CLI."""
    p = sub.add_parser(
        "demo", parents=[common], help="try camber on a simulated printer (no hardware)",
        description="Start a simulated printer and the daemon (on a free port, in a fresh "
                    "folder), drop a sample domed part with a non-planar surface into the inbox "
                    "and open the dashboard. Everything it started ends with it.",
    )
    p.add_argument("--headless", action="store_true",
                   help="no dashboard: print the job's progress as lines")
    p.add_argument("--exit-when-done", action="store_true",
                   help="exit when the print ends: 0 when it completed, 1 with the reason if not")
    p.add_argument("--dir", metavar="DIR", default=None,
                   help="keep each run in a fresh folder DIR/<time>-<pid> (config, data, "
                        "inbox, logs); default: a temp folder removed at the end")
    p.add_argument("--keep", action="store_true", help="keep the temp folder at the end")
    p.add_argument("--time-scale", type=float, default=DEFAULT_TIME_SCALE, metavar="F",
                   help=f"the simulator's time scale (default {DEFAULT_TIME_SCALE}; 0 = instant)")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="with --headless: give up after S seconds (default 600)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..demo import run
    from ..errors import CamberError

    if args.time_scale < 0:
        raise CamberError("--time-scale: must be >= 0")
    return run(args.dir, args.keep, args.headless, args.exit_when_done, args.time_scale,
               args.timeout)
