"""`camber print FILE.gcode|MODEL.stl --port PORT [--baud N] [--profile P]`: stream one job.

A progress bar on stderr (when it is a terminal), a summary at the end (lines, resends,
timeouts, lines/s). Exit 0 when every line was acknowledged; 1 (RunFailed) with the reason when
the print failed; 2 for bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
from pathlib import Path
from typing import Any

from ..errors import CamberError, RunFailed


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `print` to the CLI."""
    p = sub.add_parser(
        "print", parents=[common], help="stream a G-code file (or a sliced STL) to a printer",
        description="Stream one job to a printer over a serial port or pyserial URL, with "
                    "acknowledgements, resends and timeouts; a summary at the end.",
    )
    p.add_argument("file", metavar="FILE.gcode|MODEL.stl")
    p.add_argument("--port", required=True, help="device path or pyserial URL (socket://...)")
    p.add_argument("--baud", type=int, default=None, help="baud rate (default: the profile's)")
    p.add_argument("--profile", default="marlin-generic", help="firmware profile name or path")
    p.add_argument("--timeout", type=float, default=10.0, help="handshake timeout, s")
    p.set_defaults(func=_run)


def _gcode_for(path: Path, profile: Any, workdir: Path) -> Path:
    if path.suffix.lower() != ".stl":
        return path
    from camber.slicer.pipeline import SliceSettings, slice_model, write_gcode

    result = slice_model(path, profile, SliceSettings())
    if not result.report.ok:
        from ..errors import NotPrintable

        v = result.report.violations[0]
        raise NotPrintable(f"{len(result.report.violations)} clearance/reach violations; first: "
                           f"layer {v.layer} at ({v.x:.1f}, {v.y:.1f}): {v.what}", path)
    out = workdir / (path.stem + ".gcode")
    write_gcode(result, out)
    return out


def _run(args: argparse.Namespace) -> int:
    from .. import profiles
    from ..jobfile import scan
    from ..printer import Printer, PrinterEvent

    profile = profiles.load(args.profile)
    path = Path(args.file)
    if not path.is_file():
        raise CamberError("no such file", path)
    tty = sys.stderr.isatty()
    with tempfile.TemporaryDirectory(prefix="camber-print-") as tmp:
        gcode = _gcode_for(path, profile, Path(tmp))
        scan(gcode)  # bad input fails here, before the port is opened
        bar: Any = None
        task: Any = None
        if tty:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            bar = Progress(TextColumn("{task.description}"), BarColumn(),
                           TextColumn("{task.percentage:>5.1f}%  layer {task.fields[layer]}"),
                           TimeRemainingColumn(), transient=True)

        def on_event(ev: PrinterEvent) -> None:
            if bar is not None and task is not None and ev.kind == "progress":
                bar.update(task, completed=ev.data.get("lines_sent", 0),
                           total=max(1, ev.data.get("lines_total", 1)),
                           layer=ev.data.get("layer", -1))

        printer = Printer(args.port, profile, baud=args.baud, on_event=on_event, reconnect=False)
        printer.connect(timeout=args.timeout)
        try:
            if bar is not None:
                bar.start()
                task = bar.add_task(gcode.name, total=1, layer=-1)
            printer.start_job(gcode, gcode.name)
            try:
                outcome = printer.wait_job()
            except KeyboardInterrupt:  # leave the printer safe: heaters off, head lifted
                printer.cancel()
                with contextlib.suppress(TimeoutError):
                    printer.wait_job(10.0)
                raise
        finally:
            if bar is not None:
                bar.stop()
            printer.disconnect()
    s = outcome.stats
    print(f"{outcome.state}: {s.get('lines', 0)}/{s.get('lines_total', 0)} lines, "
          f"{s.get('resends', 0)} resends, {s.get('timeouts', 0)} timeouts, "
          f"{s.get('lines_per_s', 0)} lines/s in {s.get('elapsed_s', 0)} s")
    if outcome.state != "done":
        raise RunFailed(f"print {outcome.state}: {outcome.reason}", path)
    return 0
