"""`camber serve`: the daemon (inbox, job queue, printer link, local API)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `serve` to the CLI."""
    p = sub.add_parser(
        "serve", parents=[common], help="run the daemon: inbox, job queue, printer, local API",
        description="Run the camber daemon. Flags override the config file; with no config, "
                    "`camber serve --printer sim` runs against a simulated printer with data "
                    "in ./camber-data. Prints one line `camber serve: api=URL key=KEY "
                    "inbox=DIR ...` on stdout when it is ready.",
    )
    p.add_argument("--config", metavar="FILE", help="YAML config file")
    p.add_argument("--printer", metavar="sim|PORT",
                   help="serial port or pyserial URL, or 'sim' to start a simulated printer")
    p.add_argument("--baud", type=int, metavar="N", help="serial speed (default: the profile's)")
    p.add_argument("--profile", metavar="P", help="firmware profile name or path")
    p.add_argument("--inbox", metavar="DIR", help="drop folder (default: DATA/inbox)")
    p.add_argument("--data", metavar="DIR", help="data folder (default: ./camber-data)")
    p.add_argument("--api", metavar="HOST:PORT",
                   help="API address (default 127.0.0.1:8765; port 0 = any free port)")
    p.add_argument("--key", metavar="KEY",
                   help="API key (default: generated once and kept in DATA/api-key)")
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    from .. import config
    from ..daemon import serve

    cfg = config.load(args.config)
    cfg = config.apply_overrides(cfg, printer=args.printer, baud=args.baud, profile=args.profile,
                                 inbox=args.inbox, data=args.data, api=args.api, key=args.key)
    from .. import profiles

    profiles.load(cfg.printer.profile)  # a bad profile is a one-line error before anything runs
    return serve(cfg, int(getattr(args, "verbose", 0) or 0))
