"""The printer the daemon and `camber print` drive: a port, its reader thread, a ticker thread
and the protocol state machine (`streamer.MarlinStreamer`, or `dobot_link.DobotStreamer` for a
profile with `protocol: dobot`).

Threads: the transport's reader runs the state machine on each received chunk; a ticker thread
runs its timers and reopens a vanished port. Both hold one lock around the state machine and
write under it, so bytes go out in the order the machine made them. `on_event` is called from
these threads (never under that lock), one event at a time and in the order they were made (a
dispatch lock is held from collecting events to delivering them): a listener must be quick and
must not wait for another thread that uses the printer (the daemon only hands them to asyncio).
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from camber.slicer.profile import Profile

from .errors import RunFailed
from .jobfile import JobFile, Progress
from .protocol.marlin import LineSplitter
from .streamer import MarlinStreamer, StreamOptions
from .transport.serial_port import PortError, SerialTransport


@dataclass(frozen=True)
class PrinterEvent:
    """kind: "state", "temperature", "progress", "log", "console" or "job_done"."""

    kind: str
    data: dict[str, Any]


@dataclass
class PrinterStatus:
    """A snapshot of the printer (see DEVELOPING.md, Host link contracts)."""

    connected: bool
    state: str
    port: str
    temps: dict[str, dict[str, float | None]] = field(default_factory=dict)
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    job: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict."""
        return asdict(self)


@dataclass(frozen=True)
class JobOutcome:
    """How a job ended: state "done", "failed" or "cancelled"; reason; stats (lines, resends,
    timeouts, lines_per_s, elapsed_s...)."""

    state: str
    reason: str
    stats: dict[str, Any]


class LinkMachine(Protocol):
    """What the printer needs of a protocol state machine (Marlin or Dobot)."""

    @property
    def state(self) -> str: ...
    @property
    def temps(self) -> dict[str, tuple[float, float | None]]: ...
    @property
    def position(self) -> list[float]: ...

    def connected(self, now: float) -> None: ...
    def port_lost(self, now: float, reason: str) -> None: ...
    def receive_bytes(self, data: bytes, now: float) -> None: ...
    def tick(self, now: float) -> None: ...
    def next_deadline(self, now: float) -> float: ...
    def take_output(self) -> bytes: ...
    def take_events(self) -> list[tuple[str, dict[str, Any]]]: ...
    def prepare_job(self, path: Path) -> Any: ...
    def start_job(self, name: str, prepared: Any, now: float) -> None: ...
    def pause(self, now: float) -> None: ...
    def resume(self, now: float) -> None: ...
    def cancel(self, now: float) -> None: ...
    def emergency_stop(self, now: float) -> None: ...
    def console(self, command: str, now: float) -> None: ...
    def job_status(self, now: float) -> dict[str, Any]: ...
    def has_job(self) -> bool: ...


class MarlinMachine:
    """MarlinStreamer behind the LinkMachine interface (bytes in, job files in)."""

    def __init__(self, profile: Profile) -> None:
        s = profile.streaming
        self.s = MarlinStreamer(StreamOptions(
            rx_buffer=s.rx_buffer, one_line_at_a_time=s.one_line_at_a_time,
            ok_timeout=s.ok_timeout, z_max=profile.build_volume.z.max))
        self.splitter = LineSplitter()

    state = property(lambda self: self.s.state)
    temps = property(lambda self: self.s.temps)

    @property
    def position(self) -> list[float]:
        """[x, y, z, e]: where the job's G-code has put the head, else the last M114."""
        if self.s.job is not None and self.s.job.final is None:
            p = self.s.moves.pos
            return [p["X"], p["Y"], p["Z"], p["E"]]
        return self.s.position

    def connected(self, now: float) -> None:
        self.splitter = LineSplitter()
        self.s.connected(now)

    def port_lost(self, now: float, reason: str) -> None:
        self.s.port_lost(now, reason)

    def receive_bytes(self, data: bytes, now: float) -> None:
        for line in self.splitter.feed(data):
            self.s.receive(line, now)

    def tick(self, now: float) -> None:
        self.s.tick(now)

    def next_deadline(self, now: float) -> float:
        return self.s.next_deadline(now)

    def take_output(self) -> bytes:
        return self.s.take_output()

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        return self.s.take_events()

    def prepare_job(self, path: Path) -> JobFile:
        """Scan the file (CamberError for bad input); no state is touched."""
        return JobFile(path)

    def start_job(self, name: str, prepared: Any, now: float) -> None:
        job: JobFile = prepared
        lines: Any = job.commands()
        self.s.start_job(name, lines, Progress(job.info.commands, job.info.estimated_s),
                         job.info.layer_count, now)

    def pause(self, now: float) -> None:
        self.s.pause(now)

    def resume(self, now: float) -> None:
        self.s.resume(now)

    def cancel(self, now: float) -> None:
        self.s.cancel(now)

    def emergency_stop(self, now: float) -> None:
        self.s.emergency_stop(now)

    def console(self, command: str, now: float) -> None:
        self.s.console(command, now)

    def job_status(self, now: float) -> dict[str, Any]:
        return self.s.job_status(now)

    def has_job(self) -> bool:
        return self.s.job is not None and self.s.job.final is None


def _machine_for(profile: Profile) -> LinkMachine:
    if profile.protocol == "dobot":
        from .dobot_link import DobotMachine

        return DobotMachine(profile)
    return MarlinMachine(profile)


class Printer:
    """One printer on one port. See DEVELOPING.md "Host link contracts".

    port: a device path or pyserial URL; baud: None for the profile's; on_event: called with
    PrinterEvent from the printer's threads. reconnect: reopen a vanished port every
    `reconnect_s` seconds until :meth:`disconnect`.
    """

    def __init__(self, port: str, profile: Profile, baud: int | None = None,
                 on_event: Callable[[PrinterEvent], None] | None = None, *,
                 reconnect: bool = True, reconnect_s: float = 1.0,
                 machine: LinkMachine | None = None) -> None:
        self.port = port
        self.profile = profile
        self.baud = baud or profile.baud
        self.on_event = on_event
        self.reconnect = reconnect
        self.reconnect_s = reconnect_s
        self.m: LinkMachine = machine or _machine_for(profile)
        self._lock = threading.RLock()
        # held from taking the machine's events to delivering them, so that the two threads
        # (reader, ticker) deliver them in the order they were made; never taken under _lock
        self._dispatch_lock = threading.RLock()
        self._transport: SerialTransport | None = None
        self._ticker: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._want_connected = False
        self._state_changed = threading.Condition()
        self._outcome: JobOutcome | None = None
        self._job_done = threading.Event()
        self._job_active = False
        self._last_reason = ""
        self._starting = False           # start_job is reading the file (outside the lock)
        self._start_request: str | None = None   # "cancel" or "pause" asked for meanwhile
        self._extra_events: list[tuple[str, dict[str, Any]]] = []   # the printer's own

    # ------------------------------------------------------------------ connection

    def connect(self, timeout: float = 10.0) -> None:
        """Open the port and handshake; RunFailed if the printer does not answer in time."""
        self._want_connected = True
        self._stop.clear()
        self._open()
        if self._ticker is None or not self._ticker.is_alive():
            self._ticker = threading.Thread(target=self._tick_loop, name="printer-tick",
                                            daemon=True)
            self._ticker.start()
        deadline = time.monotonic() + timeout
        failed = False
        with self._state_changed:
            while self.m.state not in ("idle", "printing", "paused"):
                left = deadline - time.monotonic()
                if self.m.state == "error" or left <= 0:
                    failed = True
                    break
                self._state_changed.wait(min(left, 0.1))
        if failed:  # disconnect outside the condition: it joins the ticker, which notifies it
            why = self._last_reason or "no answer"
            self.disconnect()
            raise RunFailed(f"printer did not answer the handshake ({why})", self.port)

    def _open(self) -> None:
        t = SerialTransport(self.port, self.baud, self._on_data, self._on_lost)
        try:
            t.open()
        except PortError as err:
            raise RunFailed(str(err), self.port) from None
        with self._lock:
            self._transport = t
            self.m.connected(time.monotonic())
            self._flush()

    def disconnect(self) -> None:
        """Close the port and stop the threads (a running job fails: "disconnected")."""
        self._want_connected = False
        self._stop.set()
        self._wake.set()
        with self._lock:
            t, self._transport = self._transport, None
            if t is not None and self.m.state != "disconnected":
                self.m.port_lost(time.monotonic(), "disconnected by request")
        if t is not None:
            t.close()
        self._dispatch()
        tk = self._ticker
        if tk is not None and tk is not threading.current_thread():
            tk.join(timeout=2.0)
        self._ticker = None

    def _on_data(self, data: bytes) -> None:
        with self._lock:
            self.m.receive_bytes(data, time.monotonic())
            self._flush()
        self._dispatch()

    def _on_lost(self, reason: str) -> None:
        with self._lock:
            self._transport = None
            self.m.port_lost(time.monotonic(), reason)
            self.m.take_output()
        self._dispatch()
        self._wake.set()

    def _flush(self) -> None:
        """Write what the state machine wants sent (called with the lock held)."""
        out = self.m.take_output()
        t = self._transport
        if out and t is not None:
            with contextlib.suppress(PortError):  # the reader reports a vanished port
                t.write(out)

    def _tick_loop(self) -> None:
        next_open = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if self._transport is None:
                if self._want_connected and self.reconnect and now >= next_open:
                    next_open = now + self.reconnect_s
                    with contextlib.suppress(RunFailed):
                        self._open()
                self._dispatch()
                self._wake.wait(self.reconnect_s / 4)
                self._wake.clear()
                continue
            with self._lock:
                self.m.tick(now)
                self._flush()
                deadline = self.m.next_deadline(now)
            self._dispatch()
            self._wake.wait(max(0.001, deadline - time.monotonic()))
            self._wake.clear()

    def _dispatch(self) -> None:
        with self._dispatch_lock:
            with self._lock:
                events = self.m.take_events()
                if self._extra_events:
                    events += self._extra_events
                    self._extra_events = []
            self._deliver(events)

    def _deliver(self, events: list[tuple[str, dict[str, Any]]]) -> None:
        for kind, data in events:
            if kind == "state":
                self._last_reason = data.get("reason", "") or self._last_reason
                with self._state_changed:
                    self._state_changed.notify_all()
            if kind == "job_done":
                self._outcome = JobOutcome(data["state"], data["reason"], data["stats"])
                self._job_active = False
                self._job_done.set()
            if self.on_event is not None:
                with contextlib.suppress(Exception):  # a listener's bug must not kill the link
                    self.on_event(PrinterEvent(kind, data))

    # ------------------------------------------------------------------ jobs

    def start_job(self, gcode_path: str | Path, name: str | None = None) -> None:
        """Start streaming a G-code file; returns once the file is checked and the first lines
        are on their way. CamberError for a bad file, RunFailed if the printer is not idle."""
        path = Path(gcode_path)
        with self._lock:
            if self.m.state != "idle" or self._starting:
                raise RunFailed(f"printer is {'starting a job' if self._starting else self.m.state}"
                                ", not idle", self.port)
            self._starting = True
            self._start_request = None
        try:
            prepared = self.m.prepare_job(path)  # reads the whole file once: outside the lock
        except BaseException:
            with self._lock:
                self._starting = False
            raise
        with self._lock:
            self._starting = False
            request, self._start_request = self._start_request, None
            if self.m.state != "idle":
                raise RunFailed(f"printer is {self.m.state}, not idle", self.port)
            self._outcome = None
            self._job_done.clear()
            if request == "cancel":  # asked for while the file was read: nothing of it runs
                self._extra_events.append(("job_done", {
                    "state": "cancelled", "reason": "cancelled by request before it started",
                    "stats": {"lines": 0}}))
            else:
                now = time.monotonic()
                self.m.start_job(name or path.name, prepared, now)
                self._job_active = True
                if request == "pause":
                    self.m.pause(now)
                self._flush()
        self._dispatch()
        self._wake.set()

    def wait_job(self, timeout: float | None = None) -> JobOutcome:
        """Block until the job ends; TimeoutError if `timeout` seconds pass first."""
        if not self._job_done.wait(timeout):
            raise TimeoutError("the job is still running")
        assert self._outcome is not None
        return self._outcome

    def _request(self, fn: Callable[[float], None]) -> None:
        with self._lock:
            fn(time.monotonic())
            self._flush()
        self._dispatch()
        self._wake.set()

    def _while_starting(self, request: str | None) -> bool:
        """Remember a pause or cancel (None: a resume) asked for while start_job reads the
        file; it is applied as the job starts. False when no job is starting."""
        with self._lock:
            if not self._starting:
                return False
            if request is None:
                if self._start_request == "pause":
                    self._start_request = None
            elif self._start_request != "cancel":
                self._start_request = request
            return True

    def pause(self) -> None:
        """Stop feeding the job and lift the head."""
        if not self._while_starting("pause"):
            self._request(self.m.pause)

    def resume(self) -> None:
        """Lower the head and go on."""
        if not self._while_starting(None):
            self._request(self.m.resume)

    def cancel(self) -> None:
        """End the job: heaters off, head lifted; the outcome is "cancelled"."""
        if not self._while_starting("cancel"):
            self._request(self.m.cancel)

    def emergency_stop(self) -> None:
        """M112 now (or the Dobot's force stop); the job fails."""
        self._request(self.m.emergency_stop)

    def send_console(self, line: str) -> None:
        """Send a command typed by hand; replies come as "console" events."""
        self._request(lambda now: self.m.console(line, now))

    def status(self) -> PrinterStatus:
        """A snapshot for the daemon and the dashboard."""
        with self._lock:
            now = time.monotonic()
            state = self.m.state
            temps = {k: {"actual": a, "target": t} for k, (a, t) in self.m.temps.items()}
            job = self.m.job_status(now) if self.m.has_job() else None
            return PrinterStatus(
                connected=self._transport is not None and state != "disconnected",
                state=state, port=self.port, temps=temps, position=list(self.m.position),
                job=job)
