"""The `camber` command: subcommands, shared flags and the one error path.

Each subcommand lives in `camber.host.commands.<name>` and exposes
`register(subparsers, common) -> None`, which adds its parser and sets `func(args) -> int`.
Heavy imports (numpy, trimesh, textual) happen inside `func`, so `camber --help` stays fast.

Exit codes: 0 ok, 1 a run that failed (print, link), 2 bad input, 3 not printable (clearance or
reach), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import NoReturn

from .errors import CamberError

# Subcommands in the order `camber --help` lists them. Each issue adds its own when it works.
COMMANDS = ["profiles", "print", "slice", "plan", "check", "serve", "jobs", "dashboard", "demo",
            "sim"]


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of usage text (exit 2)."""

    def error(self, message: str) -> NoReturn:
        raise CamberError(f"{message} (see '{self.prog} --help')")


def _version() -> str:
    try:
        return version("camber")
    except PackageNotFoundError:  # running from a source tree without an install
        return "0+unknown"


def build_parser() -> argparse.ArgumentParser:
    """The whole command-line parser, with every registered subcommand."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "-v", "--verbose", action="count", default=argparse.SUPPRESS,
        help="more log output (-vv for debug logging)",
    )
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS,
        help="show tracebacks for errors",
    )
    parser = _Parser(
        prog="camber",
        description="camber: a printer host for non-planar 3D printing.",
        parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"camber {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(f"camber.host.commands.{name}")
        module.register(sub, common)
    return parser


def _setup_logging(verbosity: int) -> None:
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _input_error_types() -> tuple[type[BaseException], ...]:
    """Error types that mean bad input from any part of camber (each has path and problem)."""
    from camber.simulator.errors import SimulatorInputError
    from camber.slicer.errors import SlicerInputError

    return (SlicerInputError, SimulatorInputError)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `camber` console script; returns the exit code."""
    raw = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in raw
    try:
        parser = build_parser()
        args = parser.parse_args(raw)
        debug = bool(getattr(args, "debug", False))
        _setup_logging(int(getattr(args, "verbose", 0) or 0))
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        return int(args.func(args) or 0)
    except CamberError as err:
        if debug:
            raise
        print(f"error: {err.line()}", file=sys.stderr)
        return err.exit_code
    except _input_error_types() as err:
        if debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # the last resort: one line, never a traceback without --debug
        if debug:
            raise
        print(
            f"internal error: {err.__class__.__name__}: {err} (run with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
