"""The dashboard's parts on their own: braille canvas, status reading, start-up line, and the app
driven by the pilot with no daemon (keys, confirmation, console, command palette)."""

from __future__ import annotations

import io
from typing import Any

from rich.console import Console
from textual.widgets import Static

from camber.host.demo import sample_part
from camber.host.tui.app import DashboardApp
from camber.host.tui.client import parse_startup_line
from camber.host.tui.model import StatusView, fmt_duration, fmt_temp
from camber.host.tui.screens.confirm import ConfirmScreen
from camber.host.tui.screens.console import ConsoleScreen
from camber.host.tui.widgets.canvas import BrailleCanvas, Projector, bounds, draw_paths
from camber.host.tui.widgets.graph import graph_rows
from camber.host.tui.widgets.job import JobPanel
from camber.host.tui.widgets.preview import LayerPreview


def test_braille_dots_and_lines() -> None:
    c = BrailleCanvas(2, 1)
    c.dot(0, 0)
    c.dot(3, 3)
    assert c.rows_text() == ["\u2801\u2880"]
    c = BrailleCanvas(4, 1)
    c.line(0, 0, 7, 0)  # the whole top dot row of four cells
    assert c.rows_text() == ["\u2809" * 4]
    c.dot(100, 100)  # outside: ignored
    assert c.tag_at(0, 0) == 0


def test_projector_keeps_aspect_and_centres() -> None:
    c = BrailleCanvas(20, 5)  # 40 x 20 dots
    paths = [[(0.0, 0.0), (10.0, 10.0)]]  # a square box
    proj = Projector(bounds(paths, 0, 1), c)
    (x0, y0), (x1, y1) = proj(0, 0), proj(10, 10)
    assert abs((x1 - x0) - (y0 - y1)) < 1e-9  # same scale both ways, v flipped
    assert abs((x0 + x1) / 2 - (c.width - 1) / 2) < 1e-9  # centred
    draw_paths(c, paths, proj, 0, 1)
    assert any(ch != " " for row in c.rows_text() for ch in row)


def test_status_read_is_defensive() -> None:
    empty = StatusView.read({})
    assert empty.printer_state == "unknown" and empty.job is None and empty.queue == ()
    junk = StatusView.read({"printer": "x", "queue": "y", "job": 3})
    assert junk.printer_state == "unknown" and junk.job is None
    full = StatusView.read({
        "printer": {"connected": True, "state": "printing", "port": "/dev/pts/1",
                    "temps": {"hotend": {"actual": 200.5, "target": 210},
                              "bed": {"actual": "59.9", "target": None}},
                    "job": {"name": "a.stl", "layer": 3, "layer_count": 10, "progress": 1.7,
                            "elapsed_s": 65, "remaining_s": None, "filament_mm": 1500}},
        "job": {"id": 7, "name": "a.stl", "state": "printing"},
        "queue": [{"id": 8, "file": "b.stl", "state": "ready"}, "garbage"],
    })
    assert full.hotend.actual == 200.5 and full.hotend.target == 210
    assert full.bed.actual == 59.9 and full.bed.target is None
    assert full.job is not None and full.job.id == 7 and full.job.layer == 3
    assert full.job.progress == 1.0  # clamped
    assert [r.name for r in full.queue] == ["b.stl"]


def test_formats() -> None:
    assert fmt_duration(None) == "--:--"
    assert fmt_duration(65) == "1:05"
    assert fmt_duration(3725) == "1:02:05"
    assert fmt_temp(StatusView.read({}).hotend) == "-- °C"


def test_startup_line_as_the_daemon_prints_it() -> None:
    line = ("camber serve: api=http://127.0.0.1:40123 key=abc123def inbox=/tmp/x/inbox "
            "data=/tmp/x printer=/dev/pts/4 sim_log=/tmp/x/sim.jsonl pid=99")
    s = parse_startup_line(line)
    assert s is not None and s.api == "http://127.0.0.1:40123" and s.key == "abc123def"
    assert s.inbox == "/tmp/x/inbox" and s.fields["sim_log"] == "/tmp/x/sim.jsonl"
    assert parse_startup_line("INFO something else") is None


def test_sample_part_is_a_watertight_dome() -> None:
    mesh = sample_part(size=20.0, height=6.0, a=-0.01, b=-0.01)
    assert mesh.is_watertight
    lo, hi = mesh.bounds
    assert abs(hi[2] - 6.0) < 1e-6 and abs(lo[2]) < 1e-9
    corner_top = max(v[2] for v in mesh.vertices if abs(v[0]) > 9.99 and abs(v[1]) > 9.99)
    assert abs(corner_top - (6.0 - 0.01 * 200)) < 1e-6


async def test_keys_without_daemon_ask_and_report() -> None:
    app = DashboardApp(None, sample_interval=3600.0)
    async with app.run_test(size=(80, 24)) as pilot:
        status = app.query_one("#status")
        assert "disconnected" in str(status.render())
        await pilot.press("e")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("n")
        assert not isinstance(app.screen, ConfirmScreen)
        assert not any("emergency_stop" in line for line in app.events_log.lines_added)
        await pilot.press("e", "y")
        await pilot.pause()
        assert any("emergency_stop: no daemon" in line for line in app.events_log.lines_added)
        await pilot.press("g")
        assert isinstance(app.screen, ConsoleScreen)
        await pilot.press(*"M105", "enter")
        await pilot.pause()
        assert app.screen.lines[-2:] == ["> M105", "! no daemon"]
        await pilot.press("escape")
        assert not isinstance(app.screen, ConsoleScreen)


async def test_palette_lists_the_printer_commands() -> None:
    app = DashboardApp(None, sample_interval=3600.0)
    async with app.run_test(size=(80, 24)):
        titles = [c.title for c in app.get_system_commands(app.screen)]
        for want in ("Pause", "Resume", "Cancel print", "Emergency stop", "Connect printer",
                     "Start next job", "Console"):
            assert want in titles


async def test_job_panel_and_preview_show_a_status() -> None:
    app = DashboardApp(None, sample_interval=3600.0)
    async with app.run_test(size=(100, 30)) as pilot:
        app.apply_status({"printer": {"state": "printing", "connected": True,
                                      "job": {"layer": 4, "layer_count": 20, "progress": 0.25,
                                              "elapsed_s": 30, "remaining_s": 90}},
                          "job": {"id": 2, "name": "dome.stl", "state": "printing"}})
        await pilot.pause()
        job = app.query_one("#job", JobPanel)
        texts = [str(w.render()) for w in job.query(Static)]
        assert "#2 dome.stl (printing)" in texts
        assert "layer 5 of 20" in texts
        assert any("elapsed 0:30" in t and "left 1:30" in t for t in texts)
        preview = app.query_one("#preview", LayerPreview)
        paths: list[Any] = [[[0, 0, 1], [10, 0, 1.5], [10, 10, 1], [0, 0, 1]]]
        preview.set_layer(4, paths, 20)
        await pilot.pause()
        console = Console(width=preview.content_size.width, record=True, file=io.StringIO())
        console.print(preview.render())
        text = console.export_text()
        assert text.splitlines()[0].startswith("layer 5 of 20")
        assert sum(ch not in " \n│" for ch in text.split("\n", 1)[1]) > 10  # dots drawn


def test_temperature_graph_has_a_fixed_scale() -> None:
    # A steady 210 °C at its target fills the graph nearly to the top, not the bottom row.
    lines, target_row, top = graph_rows([210.0] * 5, 210.0, cols=5, rows=4)
    assert top > 210.0 and target_row == 0
    assert lines[-1] == "█" * 5 and lines[1] == "█" * 5
    # Room temperature against a 210 target stays near the bottom.
    lines, target_row, _ = graph_rows([21.0] * 3, 210.0, cols=6, rows=4)
    assert lines[0] == lines[1] == lines[2] == " " * 6
    assert lines[3] == "   " + lines[3][3] * 3 and lines[3][3] != " "


def test_preview_thins_dense_layers() -> None:
    preview = LayerPreview()
    dense: list[Any] = [[[i * 0.001, 0.0, 1.0] for i in range(20000)], [[0, 0, 1], [1, 1, 1]]]
    preview.add_layer(3, dense)
    kept = preview.cached[3]
    assert sum(len(p) for p in kept) <= 6100
    assert kept[0][-1] == dense[0][-1] and kept[1] == dense[1]  # ends kept, short paths whole
