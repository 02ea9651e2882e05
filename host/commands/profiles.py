"""`camber profiles` and `camber profiles show NAME|PATH`."""

from __future__ import annotations

import argparse
from typing import Any

from .. import profiles


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `profiles` to the CLI."""
    p = sub.add_parser(
        "profiles", parents=[common], help="list firmware profiles, or show one resolved",
        description="List the shipped firmware profiles, or validate one and print it resolved.",
    )
    psub = p.add_subparsers(dest="profiles_command", metavar="ACTION", parser_class=type(p))
    show = psub.add_parser(
        "show", parents=[common], help="validate a profile and print it with defaults filled in",
    )
    show.add_argument("profile", metavar="NAME|PATH", help="profile name or path to a .yaml file")
    show.set_defaults(func=_show)
    p.set_defaults(func=_list)


def _list(args: argparse.Namespace) -> int:
    for name in profiles.shipped_names():
        prof = profiles.load(name)
        print(f"{name:28s} {prof.kind:7s} {prof.protocol:7s} {prof.description}")
    return 0


def _show(args: argparse.Namespace) -> int:
    import yaml

    prof = profiles.load(args.profile)
    data = prof.model_dump(mode="json")
    data["line_width"] = prof.effective_line_width
    print(yaml.safe_dump(data, sort_keys=False, default_flow_style=None), end="")
    return 0
