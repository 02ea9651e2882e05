"""`camber dashboard [--url URL] [--key KEY]`: the terminal dashboard of a running daemon."""

from __future__ import annotations

import argparse
import os
from typing import Any

DEFAULT_URL = "http://127.0.0.1:8765"


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `dashboard` to the CLI."""
    p = sub.add_parser(
        "dashboard", parents=[common], help="the terminal dashboard of a running daemon",
        description="Attach a terminal dashboard to a running `camber serve`. Quitting it (q) "
                    "leaves the daemon and any print running.",
    )
    p.add_argument("--url", default=os.environ.get("CAMBER_URL", DEFAULT_URL),
                   help=f"the daemon's API address (default $CAMBER_URL or {DEFAULT_URL})")
    p.add_argument("--key", default=os.environ.get("CAMBER_KEY"),
                   help="the daemon's API key (default $CAMBER_KEY)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..errors import CamberError
    from ..tui.app import DashboardApp

    url = str(args.url)
    if not url.startswith(("http://", "https://")):
        if ":" not in url:
            raise CamberError(f"--url {url!r}: expected http://HOST:PORT")
        url = "http://" + url
    DashboardApp(url, args.key).run()
    return 0
