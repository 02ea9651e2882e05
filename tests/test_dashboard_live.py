"""The dashboard driven by Textual's pilot against a real `camber serve --printer sim` (the
daemon starts the real simulator): a print's progress and temperatures, pause/resume reaching
the simulator, emergency stop asking first, the console, the queue keys and a daemon restart."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from camber.host.commands.dashboard import from_data_folder
from camber.host.demo import write_sample
from camber.host.tui.app import DashboardApp
from camber.host.tui.client import parse_startup_line
from camber.host.tui.screens.confirm import ConfirmScreen
from camber.host.tui.screens.console import ConsoleScreen
from camber.host.tui.widgets.queue import QueueTable
from camber.host.tui.widgets.status import StatusBar
from camber.host.tui.widgets.temperatures import TemperaturePanel

pytestmark = pytest.mark.timeout(180)

KEY = "dashboard-test-key"


@dataclass
class Serve:
    """A running `camber serve` subprocess."""

    proc: subprocess.Popen[bytes]
    url: str
    key: str
    inbox: Path
    sim_log: Path | None
    stderr: Path

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        with contextlib.suppress(ProcessLookupError, PermissionError):  # what is left (sim)
            os.killpg(self.proc.pid, signal.SIGKILL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_serve(folder: Path, *, port: int = 0, time_scale: float = 0.2,
                confirm: bool = False) -> Serve:
    """Start the real daemon with a simulated printer; wait for its start-up line."""
    folder.mkdir(parents=True, exist_ok=True)
    cfg = folder / "camber.yaml"
    cfg.write_text(
        "data: data\n"
        f"printer: {{port: sim, profile: marlin-generic, sim_time_scale: {time_scale}}}\n"
        f"api: {{listen: '127.0.0.1:{port}', key: {KEY}}}\n"
        "inbox: {stable_s: 0.2, sidecar_wait_s: 0.5, poll_s: 0.2}\n"
        f"jobs: {{require_confirmation: {'true' if confirm else 'false'}}}\n",
        encoding="utf-8")
    out, err = folder / "serve.out", folder / "serve.err"
    with out.open("ab") as fo, err.open("ab") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "camber.host.cli", "serve", "--config", str(cfg)],
            stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, cwd=folder,
            env=dict(os.environ, PYTHONUNBUFFERED="1"), start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        text = out.read_bytes().decode("utf-8", "replace")
        for line in text.splitlines():
            found = parse_startup_line(line)
            if found is not None and proc.poll() is None and f"pid={proc.pid}" in line:
                sim = found.fields.get("sim_log")
                return Serve(proc, found.api, KEY,
                             Path(found.inbox or folder / "data" / "inbox"),
                             Path(sim) if sim else None, err)
        if proc.poll() is not None:
            pytest.fail(f"camber serve exited {proc.returncode}: {err.read_text()[-2000:]}")
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"camber serve printed no start-up line: {err.read_text()[-2000:]}")


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Serve]]:
    started: list[Serve] = []

    def start(**kw: Any) -> Serve:
        s = start_serve(tmp_path / "daemon", **kw)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


async def api(s: Serve, method: str, path: str, body: Any = None) -> Any:
    """Ask the daemon directly (the test's own view, independent of the app)."""
    async with aiohttp.ClientSession(headers={"X-Api-Key": s.key}) as session, \
            session.request(method, s.url + path, json=body) as resp:
        assert resp.status < 400, await resp.text()
        return await resp.json()


async def until(cond: Callable[[], Any], timeout: float, what: str) -> Any:
    """Poll `cond` (sync or async) until it is truthy."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if asyncio.iscoroutine(value):
            value = await value
        if value:
            return value
        await asyncio.sleep(0.2)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def sim_commands(s: Serve) -> list[str]:
    """The commands the simulator executed so far (its JSON-lines log)."""
    assert s.sim_log is not None, "the daemon did not report the simulator's log"
    if not s.sim_log.exists():
        return []
    cmds = []
    for line in s.sim_log.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line being written
        if isinstance(rec, dict) and "cmd" in rec:
            cmds.append(str(rec["cmd"]))
    return cmds


def drop_sample(s: Serve, staging: Path) -> None:
    stl, sidecar = write_sample(staging)
    os.replace(sidecar, s.inbox / sidecar.name)
    os.replace(stl, s.inbox / stl.name)


def gcode_job(layers: int = 3, moves: int = 40) -> str:
    """A small G-code job with layer marks (streamed as is by the daemon)."""
    out = ["G28", "G90", "M82", "G92 E0", f";LAYER_COUNT:{layers}"]
    e = 0.0
    for k in range(layers):
        out.append(f";LAYER:{k}")
        out.append(f"G1 Z{0.3 * (k + 1):.2f} F600")
        for i in range(moves):
            e += 0.05
            out.append(f"G1 X{100 + (i % 20):.1f} Y{100 + k + (i // 20):.1f} E{e:.3f} F1200")
    out.append("M84")
    return "\n".join(out) + "\n"


async def test_print_progress_temps_pause_resume_estop(serve: Callable[..., Serve],
                                                       tmp_path: Path) -> None:
    s = serve(time_scale=0.25)
    app = DashboardApp(s.url, s.key, poll_interval=0.3, sample_interval=0.3)
    async with app.run_test(size=(100, 32)) as pilot:
        await until(lambda: app.link_up, 20, "the app to reach the daemon")
        drop_sample(s, tmp_path / "staging")
        temps = app.query_one("#temps", TemperaturePanel)
        # Temperatures move while the printer heats and prints.
        await until(lambda: len(set(temps.history["hotend"])) >= 3, 60, "the hotend graph to move")
        await until(lambda: (app.status_view.job is not None
                             and (app.status_view.job.progress or 0) > 0), 90,
                    "progress during the print")
        first = app.status_view.job
        assert first is not None
        await until(lambda: app.status_view.job is not None and first.progress is not None
                    and (app.status_view.job.progress or 0) > first.progress, 60,
                    "progress to advance")
        label = str(app.query_one("#hotend-label").render())
        assert "°C" in label and "/" in label  # actual / target

        # Wait until the part itself is printing (heating done, extruding moves executed).
        await until(lambda: sum(" E" in c and c.startswith("G1") for c in sim_commands(s)) > 30,
                    60, "extruding moves in the simulator")
        # Pause reaches the printer: the daemon says paused and the simulator stops executing
        # (once the moves already in its planner have run).
        await pilot.press("p")
        await until(lambda: app.status_view.printer_state == "paused", 30, "paused")
        st = await api(s, "GET", "/api/status")
        assert st["printer"]["state"] == "paused"
        counts = [len(sim_commands(s))]

        def settled() -> bool:
            counts.append(len(sim_commands(s)))
            return len(counts) >= 6 and counts[-1] == counts[-6]  # unchanged for 1 s

        await until(settled, 15, "the simulator to stop executing")
        n_paused = counts[-1]
        await asyncio.sleep(2.0)
        assert len(sim_commands(s)) == n_paused, "the simulator kept executing while paused"

        await pilot.press("r")
        await until(lambda: app.status_view.printer_state == "printing", 30, "printing again")
        await until(lambda: len(sim_commands(s)) > n_paused, 30, "the simulator to go on")

        # Emergency stop asks first; "no" leaves the print running.
        await pilot.press("e")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("n")
        assert not isinstance(app.screen, ConfirmScreen)
        await asyncio.sleep(0.8)
        assert (await api(s, "GET", "/api/status"))["printer"]["state"] == "printing"
        assert "M112" not in sim_commands(s)
        # "yes" halts it.
        await pilot.press("e")
        assert isinstance(app.screen, ConfirmScreen)
        await pilot.press("y")
        await until(lambda: app.status_view.printer_state in ("error", "disconnected", "idle")
                    and app.status_view.printer_state != "printing", 30,
                    "the printer to halt")
        assert any("emergency_stop sent" in line for line in app.events_log.lines_added)


async def test_console_round_trip(serve: Callable[..., Serve]) -> None:
    s = serve(time_scale=0.0)
    app = DashboardApp(s.url, s.key, poll_interval=0.3)
    async with app.run_test(size=(80, 24)) as pilot:
        await until(lambda: app.link_up and app.status_view.printer_connected, 40,
                    "the printer to connect")
        await pilot.press("g")
        assert isinstance(app.screen, ConsoleScreen)
        console = app.screen
        await pilot.press(*"M105", "enter")
        await until(lambda: any(line.startswith("<") and "T:" in line
                                for line in console.lines), 20, "a reply with T:")
        assert "> M105" in console.lines
        await until(lambda: "M105" in sim_commands(s), 10, "the simulator to execute M105")
        await pilot.press("escape")
        assert not isinstance(app.screen, ConsoleScreen)


async def test_queue_keys_reorder_cancel_start_next(serve: Callable[..., Serve],
                                                    tmp_path: Path) -> None:
    s = serve(time_scale=0.0, confirm=True)
    for name in ("a", "b", "c"):
        tmp = tmp_path / f".{name}.gcode"
        tmp.write_text(gcode_job(), encoding="utf-8")
        os.replace(tmp, s.inbox / f"{name}.gcode")
    app = DashboardApp(s.url, s.key, poll_interval=0.3)
    async with app.run_test(size=(100, 32)) as pilot:
        table = app.query_one("#queue", QueueTable)
        await until(lambda: len(table.rows_shown) == 3
                    and all(r.state == "ready" for r in table.rows_shown), 40,
                    "three ready jobs in the queue table")
        names = [r.name for r in table.rows_shown]
        table.focus()
        table.move_cursor(row=0)
        await pilot.press("minus")  # the first job one place later

        async def order() -> list[str]:
            st = await api(s, "GET", "/api/status")
            return [str(j.get("name") or j.get("file")) for j in st["queue"]]

        async def moved() -> bool:
            return (await order())[:2] == [names[1], names[0]]

        await until(moved, 20, "the daemon's queue to show the move")
        await until(lambda: [r.name for r in table.rows_shown][:2] == [names[1], names[0]], 10,
                    "the table to show the move")
        table.move_cursor(row=2)
        await pilot.press("x")
        cancelled = names[2]

        async def gone() -> bool:
            return cancelled not in await order()

        await until(gone, 20, "the cancelled job to leave the queue")
        jobs = (await api(s, "GET", "/api/jobs"))["jobs"]
        assert any(j["state"] == "cancelled" and cancelled in str(j.get("name"))
                   for j in jobs)
        await until(lambda: app.status_view.printer_connected, 40, "the printer to connect")
        await pilot.press("n")  # start next: the first in the queue now prints

        async def finished() -> bool:
            jobs = (await api(s, "GET", "/api/jobs"))["jobs"]
            return any(j["state"] == "done" and names[1] in str(j.get("name")) for j in jobs)

        await until(finished, 60, "the started job to print")


async def test_survives_a_daemon_restart(serve: Callable[..., Serve]) -> None:
    port = free_port()
    s = serve(port=port, time_scale=0.0)
    app = DashboardApp(s.url, s.key, poll_interval=0.3)
    async with app.run_test(size=(80, 24)):
        bar = app.query_one("#status", StatusBar)
        await until(lambda: app.link_up, 20, "connected")
        s.stop()
        await until(lambda: not app.link_up, 20, "the app to notice the daemon is gone")
        assert "disconnected" in str(bar.render())
        s2 = serve(port=port, time_scale=0.0)
        assert s2.url == s.url
        await until(lambda: app.link_up, 30, "the app to reconnect")
        assert "connected" in str(bar.render()) and "disconnected" not in str(bar.render())
        log = app.events_log.lines_added
        assert any("daemon disconnected" in line for line in log)
        assert sum("daemon connected" in line for line in log) >= 2


async def test_dashboard_finds_a_local_daemon_from_its_data_folder(tmp_path: Path) -> None:
    """`camber serve --printer sim` with a generated key; the dashboard reads URL and key from
    the data folder (what `camber dashboard` with no flags does)."""
    data = tmp_path / "data"
    out = tmp_path / "serve.out"
    with out.open("wb") as fo:
        proc = subprocess.Popen(
            [sys.executable, "-m", "camber.host.cli", "serve", "--printer", "sim", "--data",
             str(data), "--api", "127.0.0.1:0"], stdout=fo, stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL, cwd=tmp_path, env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True)
    s = Serve(proc, "", "", data / "inbox", None, tmp_path / "none")
    try:
        line = await until(lambda: parse_startup_line(out.read_text()), 60, "the start-up line")
        url, key = from_data_folder(data)
        assert url == line.api and key == line.key and key
        app = DashboardApp(url, key, poll_interval=0.3)
        async with app.run_test(size=(80, 24)):
            await until(lambda: app.link_up and app.status_view.printer_state != "unknown", 20,
                        "the app to reach the daemon")
    finally:
        s.stop()
