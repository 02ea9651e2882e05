"""`camber dashboard [--url URL] [--key KEY] [--data DIR]`: the terminal dashboard of a running
daemon."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path
from typing import Any

DEFAULT_URL = "http://127.0.0.1:8765"
DEFAULT_DATA = "camber-data"  # `camber serve`'s default data folder


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `dashboard` to the CLI."""
    p = sub.add_parser(
        "dashboard", parents=[common], help="the terminal dashboard of a running daemon",
        description="Attach a terminal dashboard to a running `camber serve`. Without --url and "
                    "--key it reads them from the daemon's data folder (its daemon.json and "
                    "api-key files) when that is on this machine. Quitting it (q) leaves the "
                    "daemon and any print running.",
    )
    p.add_argument("--url", default=os.environ.get("CAMBER_URL"),
                   help=f"the daemon's API address (default $CAMBER_URL, else the data folder's, "
                        f"else {DEFAULT_URL})")
    p.add_argument("--key", default=os.environ.get("CAMBER_KEY"),
                   help="the daemon's API key (default $CAMBER_KEY, else the data folder's)")
    p.add_argument("--data", metavar="DIR", default=None,
                   help=f"the daemon's data folder to read the URL and key from "
                        f"(default ./{DEFAULT_DATA} when it exists)")
    p.set_defaults(func=_run)


def from_data_folder(folder: Path) -> tuple[str | None, str | None]:
    """(url, key) as a local daemon left them in its data folder (None where missing or
    unreadable): the one lookup `camber dashboard` and `camber jobs` share."""
    from ..daemon import INFO_NAME, KEY_NAME

    url = key = None
    try:
        info = json.loads((folder / INFO_NAME).read_text(encoding="utf-8"))
        if isinstance(info, dict) and isinstance(info.get("api"), str):
            url = info["api"]
    except (OSError, ValueError):
        pass
    with contextlib.suppress(OSError):
        key = (folder / KEY_NAME).read_text(encoding="utf-8").strip() or None
    return url, key


def _run(args: argparse.Namespace) -> int:
    from ..errors import CamberError
    from ..tui.app import DashboardApp

    url, key = args.url, args.key
    folder = Path(args.data) if args.data else Path(DEFAULT_DATA)
    if args.data and not folder.is_dir():
        raise CamberError("no such folder", args.data)
    if (url is None or key is None) and folder.is_dir():
        found_url, found_key = from_data_folder(folder)
        url = url or found_url
        key = key or found_key
    url = str(url or DEFAULT_URL)
    if not url.startswith(("http://", "https://")):
        if ":" not in url:
            raise CamberError(f"--url {url!r}: expected http://HOST:PORT")
        url = "http://" + url
    DashboardApp(url, key).run()
    return 0
