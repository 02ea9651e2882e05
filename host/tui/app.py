"""The dashboard app: a Textual client of one daemon (`camber dashboard`, `camber demo`).

It polls `GET /api/status` (once a second) and listens to the event WebSocket; when the daemon
stops answering it shows "disconnected" and keeps retrying, so it survives a daemon restart. It
owns no printer state, and quitting it leaves the daemon and any print running.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterable
from dataclasses import replace
from typing import Any, ClassVar

from textual import work
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import Footer

from .client import DaemonClient, DaemonError, DaemonUnreachable
from .model import Heater, StatusView
from .screens.confirm import ConfirmScreen
from .screens.console import ConsoleScreen
from .widgets.events import EventLog
from .widgets.job import JobPanel
from .widgets.preview import LayerPreview
from .widgets.queue import QueueTable
from .widgets.status import StatusBar
from .widgets.temperatures import TemperaturePanel

# (action, title, help) of the printer commands, for the command palette.
_PALETTE = (
    ("pause", "Pause", "Pause the print (p)"),
    ("resume", "Resume", "Resume a paused print (r)"),
    ("cancel", "Cancel print", "Cancel the running print, asks first (c)"),
    ("emergency_stop", "Emergency stop", "Halt the printer at once (M112), asks first (e)"),
    ("connect", "Connect printer", "Ask the daemon to connect to the printer (o)"),
    ("start_next", "Start next job", "Start the next queued job (n)"),
    ("console", "Console", "Type G-code and read the replies (g)"),
)


class DashboardApp(App[None]):
    """The camber dashboard. `url`/`key` name the daemon; `url=None` runs it with no link
    (for tests that feed it fixed data through `apply_status` and the widgets)."""

    CSS_PATH = "dashboard.tcss"
    TITLE = "camber"
    ENABLE_COMMAND_PALETTE = True
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("p", "pause", "Pause"),
        Binding("r", "resume", "Resume"),
        Binding("c", "cancel", "Cancel"),
        Binding("e", "emergency_stop", "E-stop"),
        Binding("o", "connect", "Connect"),
        Binding("n", "start_next", "Next"),
        Binding("g", "console", "Console"),
        Binding("q", "quit", "Quit"),
    ]

    def __init__(self, url: str | None, key: str | None = None, *, poll_interval: float = 1.0,
                 sample_interval: float = 1.0, intro: list[str] | None = None,
                 exit_when_done: str | None = None) -> None:
        super().__init__()
        self.intro = list(intro or [])
        self.exit_when_done = exit_when_done
        self.url = url.rstrip("/") if url else None
        self.key = key
        self.poll_interval = poll_interval
        self.sample_interval = sample_interval
        self.client: DaemonClient | None = None
        self.status_view = StatusView()
        self.link_up = False
        self.console_history: list[tuple[str, str]] = []
        self.status_count = 0  # status answers applied (tests wait on it)
        self._preview_key: tuple[Any, int] | None = None
        self._logged_state: str | None = None
        self._logged_jobs: dict[Any, str] = {}

    # --- layout -----------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        """Status line; temperatures and job beside the preview; queue beside events; footer."""
        yield StatusBar(self.url, id="status")
        with Horizontal(id="top"):
            with Vertical(id="left"):
                yield TemperaturePanel(id="temps")
                yield JobPanel(id="job")
            yield LayerPreview(id="preview")
        with Horizontal(id="bottom"):
            yield QueueTable(id="queue")
            yield EventLog(id="events")
        yield Footer(compact=True)

    @property
    def events_log(self) -> EventLog:
        """The events widget."""
        return self.query_one("#events", EventLog)

    def on_mount(self) -> None:
        """Start the link to the daemon and the graph's clock."""
        self.set_interval(self.sample_interval, self._sample)
        for line in self.intro:
            self.events_log.add("ui", line)
        if self.url is None:
            self.query_one("#status", StatusBar).set_link(False, "no daemon URL")
            return
        self.client = DaemonClient(self.url, self.key)
        self._link()

    async def on_unmount(self) -> None:
        """Close the HTTP session (the daemon carries on)."""
        if self.client is not None:
            await self.client.close()

    def get_system_commands(self, screen: Screen[Any]) -> Iterable[SystemCommand]:
        """The printer commands, then Textual's own (theme, keys, quit...)."""
        for action, title, help_text in _PALETTE:
            yield SystemCommand(title, help_text, getattr(self, f"action_{action}"))
        yield from super().get_system_commands(screen)

    # --- link to the daemon ------------------------------------------------------------------
    def set_link(self, up: bool, note: str = "") -> None:
        """Record (and show) whether the daemon answers; logs the change."""
        if up != self.link_up:
            self.events_log.add("ui", "daemon connected" if up else
                                f"daemon disconnected: {note}")
        self.link_up = up
        self.query_one("#status", StatusBar).set_link(up, note)

    @work(exclusive=True, group="link")
    async def _link(self) -> None:
        """Poll status and listen to events; on any failure, show it and start over."""
        with contextlib.suppress(NoMatches):  # the app is closing: its widgets are gone
            await self._link_loop()

    async def _link_loop(self) -> None:
        assert self.client is not None
        delay = 0.5
        while True:
            try:
                first = await self.client.status()
            except DaemonUnreachable:
                self.set_link(False, "retrying")
                await asyncio.sleep(delay)
                delay = min(delay * 2, 3.0)
                continue
            except DaemonError as err:
                self.set_link(False, f"refused: {err}")
                await asyncio.sleep(3.0)
                continue
            delay = 0.5
            self.set_link(True)
            self.apply_status(first)
            listener = asyncio.create_task(self._listen())
            try:
                while True:
                    await asyncio.sleep(self.poll_interval)
                    self.apply_status(await self.client.status())
                    if self.exit_when_done:
                        await self._check_done(self.exit_when_done)
            except (DaemonUnreachable, DaemonError) as err:
                self.set_link(False, "daemon stopped answering"
                              if isinstance(err, DaemonUnreachable) else str(err))
            finally:
                listener.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await listener

    async def _check_done(self, name: str) -> None:
        """With `exit_when_done`: quit once the job named `name` has ended (1 unless done)."""
        assert self.client is not None
        for job in await self.client.jobs():
            if name in str(job.get("name") or "") or name in str(job.get("file") or ""):
                state = job.get("state")
                if state in ("done", "failed", "cancelled", "interrupted"):
                    self.exit(return_code=0 if state == "done" else 1,
                              message=f"{name}: {state} {job.get('reason') or ''}".strip())

    async def _listen(self) -> None:
        """Read the event WebSocket; reconnect after a pause if it closes."""
        with contextlib.suppress(NoMatches):
            await self._listen_loop()

    async def _listen_loop(self) -> None:
        assert self.client is not None
        while True:
            try:
                async for event in self.client.events():
                    self.handle_event(event)
            except (DaemonUnreachable, DaemonError):
                pass
            await asyncio.sleep(1.0)

    def refresh_soon(self) -> None:
        """Fetch the status now rather than at the next poll."""
        if self.client is not None and self.link_up:
            self._refresh_once()

    @work(exclusive=True, group="refresh")
    async def _refresh_once(self) -> None:
        assert self.client is not None
        with contextlib.suppress(DaemonUnreachable, DaemonError, NoMatches):
            self.apply_status(await self.client.status())

    # --- what the daemon says ----------------------------------------------------------------
    def apply_status(self, data: Any) -> None:
        """Show one `GET /api/status` answer."""
        self.show_view(StatusView.read(data))
        self.status_count += 1

    def show_view(self, view: StatusView) -> None:
        """Show a status view in every panel."""
        self.status_view = view
        self.query_one("#status", StatusBar).set_view(view)
        self.query_one("#temps", TemperaturePanel).show(view.hotend, view.bed)
        self.query_one("#job", JobPanel).show(view.job)
        self.query_one("#queue", QueueTable).show(view.queue)
        self._note_state(view.printer_state)
        self._update_preview(view)

    def handle_event(self, event: dict[str, Any]) -> None:
        """One WebSocket event: update what it concerns and log what a person wants to see."""
        kind = str(event.get("type") or "")
        data = event.get("data") if isinstance(event.get("data"), dict) else {}
        assert isinstance(data, dict)
        when = event.get("time") if isinstance(event.get("time"), int | float) else None
        if kind == "temperature":
            temps = data.get("temps") if isinstance(data.get("temps"), dict) else data
            assert isinstance(temps, dict)
            old = self.status_view
            hotend = Heater.read(temps.get("hotend")) if "hotend" in temps else old.hotend
            bed = Heater.read(temps.get("bed")) if "bed" in temps else old.bed
            self.status_view = replace(self.status_view, hotend=hotend, bed=bed)
            self.query_one("#temps", TemperaturePanel).show(hotend, bed)
        elif kind == "progress":
            job = self.status_view.job
            if job is not None:
                fields = {k: data[k] for k in ("layer", "layer_count", "progress", "elapsed_s",
                                               "remaining_s", "filament_mm")
                          if isinstance(data.get(k), int | float)}
                for k in ("layer", "layer_count"):
                    if k in fields:
                        fields[k] = int(fields[k])
                if "layer" in fields and fields["layer"] < 0:
                    del fields["layer"]
                if fields:
                    self.status_view = replace(self.status_view, job=replace(job, **fields))
                    self.query_one("#job", JobPanel).show(self.status_view.job)
                    self._update_preview(self.status_view)
        elif kind == "console":
            text = str(data.get("line") or data.get("text") or data.get("reply") or data)
            self.console_line("<", text)
        elif kind == "log":
            level = str(data.get("level") or "").lower()
            text = str(data.get("message") or data.get("line") or data.get("text") or data)
            if "busy: processing" in text:  # the firmware's keepalive, every 2 s while busy
                return
            self.events_log.add("error" if level in ("error", "critical") else
                                "warn" if level == "warning" else "log", text, when)
        elif kind == "state":
            state = data.get("state")
            reason = data.get("reason") or data.get("message") or data.get("error")
            if isinstance(state, str):
                self._note_state(state, str(reason or ""), when)
            self.refresh_soon()
        elif kind == "job":
            ident = data.get("id")
            name = data.get("name") or data.get("file") or ""
            state = str(data.get("state"))
            if self._logged_jobs.get(ident) != state:
                self._logged_jobs[ident] = state
                text = f"#{ident} {name}: {state}"
                if data.get("reason") and state not in ("printing", "slicing", "ready"):
                    text += f" ({data['reason']})"
                self.events_log.add("error" if state in ("failed", "interrupted") else "job",
                                    text, when)
            self.refresh_soon()
        elif kind == "queue":
            self.refresh_soon()

    def _note_state(self, state: str, reason: str = "", when: float | None = None) -> None:
        """Log a printer state change once, whether a poll or an event saw it first."""
        if state == self._logged_state or state == "unknown":
            return
        before = self._logged_state
        self._logged_state = state
        if before is None:
            self.events_log.add("state", f"printer {state}", when)
            return
        text = f"printer {before} -> {state}" + (f": {reason}" if reason else "")
        self.events_log.add("error" if state == "error" else "state", text, when)

    def console_line(self, direction: str, text: str) -> None:
        """Keep a console line and show it if the console is open."""
        self.console_history.append((direction, text))
        del self.console_history[:-1000]
        if isinstance(self.screen, ConsoleScreen):
            self.screen.add(direction, text)

    def _sample(self) -> None:
        with contextlib.suppress(NoMatches):
            self.query_one("#temps", TemperaturePanel).sample()

    # --- preview -----------------------------------------------------------------------------
    def _update_preview(self, view: StatusView) -> None:
        preview = self.query_one("#preview", LayerPreview)
        job = view.job
        preview.set_job(None if job is None else job.id)
        if job is None or job.id is None or job.layer is None or self.client is None:
            return
        key = (job.id, job.layer)
        if key != self._preview_key:
            self._preview_key = key
            self._fetch_preview(job.id, job.layer)

    @work(exclusive=True, group="preview")
    async def _fetch_preview(self, job_id: Any, layer: int) -> None:
        """Fetch the current layer, then a few earlier ones for the side view. When the
        current one fails, the next status answer tries again."""
        with contextlib.suppress(NoMatches):
            await self._fetch_preview_layers(job_id, layer)

    async def _fetch_preview_layers(self, job_id: Any, layer: int) -> None:
        assert self.client is not None
        preview = self.query_one("#preview", LayerPreview)
        wanted = [layer, *sorted({round(i * layer / 6) for i in range(6)} - {layer})]
        for k in wanted:
            if k in preview.cached and k != layer:
                continue
            try:
                answer = await self.client.preview(job_id, k)
            except (DaemonError, DaemonUnreachable) as err:
                if k == layer:
                    self._preview_key = None
                    if isinstance(err, DaemonError):
                        preview.set_note(f"no preview yet: {err.message}")
                    return
                continue
            paths = answer.get("paths")
            if not isinstance(paths, list):
                if k == layer:
                    self._preview_key = None
                    return
                continue
            clean = [p for p in paths if isinstance(p, list) and p]
            count = answer.get("layer_count")
            if k == layer:
                preview.set_layer(k, clean, count if isinstance(count, int) else None)
            else:
                preview.add_layer(k, clean)

    # --- keys and commands -------------------------------------------------------------------
    @work(group="actions")
    async def _send(self, action: str) -> None:
        """POST a printer action and log what came of it."""
        with contextlib.suppress(NoMatches):
            await self._send_action(action)

    async def _send_action(self, action: str) -> None:
        if self.client is None:
            self.events_log.add("error", f"{action}: no daemon")
            return
        try:
            await self.client.printer(action)
        except DaemonError as err:
            self.events_log.add("error", f"{action} refused: {err.message}")
            self.notify(f"{action} refused: {err.message}", severity="error")
            return
        except DaemonUnreachable:
            self.events_log.add("error", f"{action}: daemon does not answer")
            return
        self.events_log.add("ui", f"{action} sent")
        self.refresh_soon()

    def action_pause(self) -> None:
        """Pause the print."""
        self._send("pause")

    def action_resume(self) -> None:
        """Resume a paused print."""
        self._send("resume")

    def action_connect(self) -> None:
        """Ask the daemon to connect to its printer."""
        self._send("connect")

    def action_start_next(self) -> None:
        """Start the next queued job."""
        self._send("start_next")

    def action_cancel(self) -> None:
        """Cancel the print, after a confirmation."""
        def answered(yes: bool | None) -> None:
            if yes:
                self._send("cancel")

        self.push_screen(ConfirmScreen("Cancel the running print?",
                                       "The head lifts and the heaters turn off.",
                                       yes_label="Cancel print"), answered)

    def action_emergency_stop(self) -> None:
        """Emergency stop (M112), after a confirmation."""
        def answered(yes: bool | None) -> None:
            if yes:
                self._send("emergency_stop")

        self.push_screen(ConfirmScreen(
            "EMERGENCY STOP?",
            "Halts the printer at once (M112): the print is lost and the firmware must be reset.",
            yes_label="Stop now"), answered)

    def action_console(self) -> None:
        """Open the G-code console."""
        if not isinstance(self.screen, ConsoleScreen):
            self.push_screen(ConsoleScreen(self.console_history))

    def on_console_screen_send(self, message: ConsoleScreen.Send) -> None:
        """A line typed in the console."""
        self.console_line(">", message.line)
        self._command(message.line)

    @work(group="actions")
    async def _command(self, line: str) -> None:
        with contextlib.suppress(NoMatches):
            await self._send_command(line)

    async def _send_command(self, line: str) -> None:
        if self.client is None:
            self.console_line("!", "no daemon")
            return
        try:
            await self.client.command(line)
        except DaemonError as err:
            self.console_line("!", f"refused: {err.message}")
        except DaemonUnreachable:
            self.console_line("!", "daemon does not answer")

    def on_queue_table_move_job(self, message: QueueTable.MoveJob) -> None:
        """Reorder the queue."""
        self._queue_call("move", message.job_id, message.position)

    def on_queue_table_cancel_job(self, message: QueueTable.CancelJob) -> None:
        """Cancel a queued job."""
        self._queue_call("cancel", message.job_id, 0)

    @work(group="actions")
    async def _queue_call(self, what: str, job_id: Any, position: int) -> None:
        with contextlib.suppress(NoMatches):
            await self._queue_request(what, job_id, position)

    async def _queue_request(self, what: str, job_id: Any, position: int) -> None:
        if self.client is None:
            return
        try:
            if what == "move":
                await self.client.move_job(job_id, position)
            else:
                await self.client.cancel_job(job_id)
        except (DaemonError, DaemonUnreachable) as err:
            self.events_log.add("error", f"job #{job_id} {what}: {err}")
            return
        self.events_log.add("ui", f"job #{job_id} {what} sent")
        self.refresh_soon()
