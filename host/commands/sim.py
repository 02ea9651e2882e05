"""`camber sim marlin|dobot`: a simulated printer on a pseudo-terminal (see camber.simulator)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `sim` to the CLI."""
    p = sub.add_parser(
        "sim", parents=[common], help="run a simulated printer (Marlin or Dobot) on a pty",
        description="Run a simulated Marlin printer or Dobot Magician on a pseudo-terminal. "
        "Prints the device path as the first line, serves until Ctrl-C/SIGTERM, then prints a "
        "JSON summary. Other hosts (OctoPrint, Pronterface) can open the path at 115200 baud.",
    )
    p.add_argument("firmware", choices=["marlin", "dobot"], help="which firmware to simulate")
    p.add_argument("--link", metavar="PATH", help="also publish the device as this symlink")
    p.add_argument("--baud", type=int, default=115200,
                   help="pace both directions at this rate, 8N1 (0 = unpaced; default 115200)")
    p.add_argument("--latency-ms", type=float, default=0.0,
                   help="delay of every line the firmware sends, ms (USB latency timer)")
    p.add_argument("--faults", metavar="SPEC", default=None,
                   help="e.g. corrupt=0.01,drop-ok=0.005,busy=0.01,resend=0.01,resend-no-ok,"
                   "reset-at=N,disconnect-at=N (Dobot: drop-reply=P,garbage=P,corrupt=P)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault generator")
    p.add_argument("--log", metavar="FILE.jsonl", help="log every executed command here")
    p.add_argument("--time-scale", type=float, default=1.0,
                   help="multiply every simulated duration by this (0 = instant; default 1)")
    p.add_argument("--profile", metavar="NAME|PATH",
                   help="firmware profile for the workspace and arm geometry (default "
                   "marlin-generic; dobot: dobot-magician-native, or dobot-magician with "
                   "--firmware marlin)")
    p.add_argument("--firmware", dest="dobot_firmware", choices=["stock", "marlin"],
                   default="stock", help="dobot only: stock binary protocol or the Marlin-based "
                   "printing firmware (default stock)")
    p.add_argument("--advanced-ok", action="store_true",
                   help="Marlin ADVANCED_OK: ok N<line> P<planner free> B<buffer free>")
    p.add_argument("--no-emergency-parser", dest="emergency_parser", action="store_false",
                   help="build without EMERGENCY_PARSER (M112 waits its turn in the buffer)")
    p.add_argument("--rx-buffer", type=int, default=128, help="RX ring size, bytes")
    p.add_argument("--queue-depth", type=int, default=32,
                   help="dobot: command queue depth (default 32)")
    p.add_argument("--reconnect-after", type=float, default=1.0,
                   help="seconds the port stays away after a disconnect-at fault")
    p.add_argument("--no-reset-on-open", dest="reset_on_open", action="store_false",
                   help="do not reboot when a program opens the port")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from camber.simulator.main import SimSettings, run

    settings = SimSettings(
        firmware=args.firmware, dobot_firmware=args.dobot_firmware, link=args.link,
        baud=args.baud, latency_ms=args.latency_ms, faults=args.faults, seed=args.seed,
        log=args.log, time_scale=args.time_scale, profile=args.profile,
        advanced_ok=args.advanced_ok, emergency_parser=args.emergency_parser,
        rx_buffer=args.rx_buffer, queue_depth=args.queue_depth,
        reconnect_after=args.reconnect_after, reset_on_open=args.reset_on_open,
    )
    return run(settings)
