"""Snapshot tests of the dashboard's main screen, idle and printing.

A live daemon cannot give a deterministic picture (temperatures drift, times tick), so these feed
the real app fixed data shaped like the daemon's API answers (status dicts, layer polylines)
through the same methods the link uses (`apply_status`, the preview's `set_layer`). The app runs
with no daemon URL, so it opens no connection. The live behaviour is tested against a real daemon
in test_dashboard_live.py.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

from camber.host.tui.app import DashboardApp
from camber.host.tui.widgets.events import EventLog
from camber.host.tui.widgets.preview import LayerPreview
from camber.host.tui.widgets.temperatures import TemperaturePanel

FIXED_TIME = 1_700_000_000.0  # the events' clock in snapshots (shown in UTC)


def idle_status() -> dict[str, Any]:
    """A connected, idle printer at room temperature, nothing queued."""
    return {
        "printer": {"connected": True, "state": "idle", "port": "/dev/pts/7",
                    "temps": {"hotend": {"actual": 21.0, "target": 0.0},
                              "bed": {"actual": 21.0, "target": 0.0}},
                    "position": [0, 0, 0, 0], "job": None},
        "job": None, "queue": [],
        "daemon": {"version": "0.1.0", "uptime_s": 12.0, "inbox": "/srv/camber/inbox",
                   "data": "/srv/camber"},
    }


def printing_status() -> dict[str, Any]:
    """Layer 12 of 27 of a domed part, two more jobs queued."""
    job = {"id": 3, "name": "dome.stl", "file": "dome.stl", "state": "printing", "reason": None,
           "progress": 0.42, "layer": 11, "layer_count": 27}
    return {
        "printer": {"connected": True, "state": "printing", "port": "/dev/pts/7",
                    "temps": {"hotend": {"actual": 209.6, "target": 210.0},
                              "bed": {"actual": 59.8, "target": 60.0}},
                    "position": [110.0, 110.0, 4.2, 812.0],
                    "job": {"name": "dome.stl", "lines_sent": 4200, "lines_total": 10000,
                            "layer": 11, "layer_count": 27, "progress": 0.42,
                            "elapsed_s": 754.0, "remaining_s": 1041.0, "filament_mm": 1873.5}},
        "job": job,
        "queue": [{"id": 4, "name": "bracket.stl", "state": "ready"},
                  {"id": 5, "name": "lid.stl", "state": "queued"}],
        "daemon": {"version": "0.1.0", "uptime_s": 900.0, "inbox": "/srv/camber/inbox",
                   "data": "/srv/camber"},
    }


def dome_layer(k: int, a: float = -0.01, half: float = 10.0,
               h: float = 0.3) -> list[list[list[float]]]:
    """Polylines of layer k of a domed block: three square perimeters and a raster, lifted onto
    z = a (x^2 + y^2) + c_k (x, y around the bed centre 110, 110)."""
    c = 6.0 - 27 * h + (k + 1) * h

    def lift(x: float, y: float) -> list[float]:
        return [110 + x, 110 + y, max(0.0, a * (x * x + y * y) + c)]

    paths = []
    for inset in (0.0, 0.5, 1.0):
        s = half - inset
        corners = [(-s, -s), (s, -s), (s, s), (-s, s), (-s, -s)]
        pts = []
        for (x0, y0), (x1, y1) in itertools.pairwise(corners):
            for i in range(10):
                t = i / 10
                pts.append(lift(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t))
        pts.append(lift(*corners[0]))
        paths.append(pts)
    s = half - 1.5
    for j in range(8):
        y = -s + 2 * s * j / 7
        row = [lift(-s + 2 * s * i / 20, y) for i in range(21)]
        paths.append(row if j % 2 == 0 else row[::-1])
    return paths


def feed(app: DashboardApp, status: dict[str, Any]) -> None:
    """Put the app into a fixed state: link up, one status answer, fixed event times."""
    log = app.query_one("#events", EventLog)
    log.clock = time.gmtime
    log.now = lambda: FIXED_TIME
    log.clear()
    app.set_link(True)
    app.apply_status(status)


def feed_printing(app: DashboardApp) -> None:
    """The printing screen: temperatures rising to target, layer 12 of a dome, some events."""
    feed(app, idle_status())
    app.apply_status(printing_status())
    hot = [21 + (210 - 21) * (1 - math.exp(-i / 12)) for i in range(60)]
    bed = [21 + (60 - 21) * (1 - math.exp(-i / 20)) for i in range(60)]
    app.query_one("#temps", TemperaturePanel).load_history(hot, bed)
    preview = app.query_one("#preview", LayerPreview)
    for k in (0, 4, 8):
        preview.cached[k] = dome_layer(k)
    preview.set_layer(11, dome_layer(11), 27)
    log = app.query_one("#events", EventLog)
    log.add("job", "#3 dome.stl: slicing", FIXED_TIME - 800)
    log.add("job", "#3 dome.stl: printing", FIXED_TIME - 754)
    log.add("job", "#4 bracket.stl: ready", FIXED_TIME - 300)


def _app() -> DashboardApp:
    return DashboardApp(None, sample_interval=3600.0)


def test_snapshot_idle_80x24(snap_compare: Any) -> None:
    async def run_before(pilot: Any) -> None:
        feed(pilot.app, idle_status())
        await pilot.pause()

    assert snap_compare(_app(), terminal_size=(80, 24), run_before=run_before)


def test_snapshot_printing_80x24(snap_compare: Any) -> None:
    async def run_before(pilot: Any) -> None:
        feed_printing(pilot.app)
        await pilot.pause()

    assert snap_compare(_app(), terminal_size=(80, 24), run_before=run_before)


def test_snapshot_printing_160x48(snap_compare: Any) -> None:
    async def run_before(pilot: Any) -> None:
        feed_printing(pilot.app)
        await pilot.pause()

    assert snap_compare(_app(), terminal_size=(160, 48), run_before=run_before)


def test_snapshot_emergency_stop_asks(snap_compare: Any) -> None:
    async def run_before(pilot: Any) -> None:
        feed_printing(pilot.app)
        await pilot.press("e")
        await pilot.pause()

    assert snap_compare(_app(), terminal_size=(80, 24), run_before=run_before)
