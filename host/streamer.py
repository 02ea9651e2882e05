"""The Marlin streaming state machine (sans-I/O: lines and the time in, bytes and events out).

States: connecting (handshake) -> idle <-> printing <-> paused; error after a halt; disconnected
when the port is gone. The pieces it uses are small and tested on their own: the protocol
(`protocol.marlin`), the in-flight window (`window.Window`), the resend history
(`history.History`), the job reader (`jobfile`), the pause/park moves (`moves.Tracker`).

How a line is never lost, doubled or reordered:
- Every line is numbered and checksummed; Marlin runs a numbered line only when its number is
  last + 1, drops a repeat of last or last - 1 silently, and refuses anything else with a resend
  request. So the host never resends on its own: only on request.
- Sending stops at the RX buffer's size in bytes of unacknowledged lines (or at one line with
  `one_line_at_a_time`).
- A resend request (or a line error, if the Resend line itself got damaged) starts a *resync*:
  nothing more is sent but one unnumbered `M105`; its `ok T:` comes after everything sent before
  it was handled, duplicate requests and oks of the same fault included. Then lines are resent
  from the requested number. Resend with or without a following ok needs no special case.
- A lost ok is noticed when no acknowledgement came for `probe_delay` (a few times the recent
  ok interval, at most `ok_timeout`): the host sends a numbered `M105` (a status query). Its
  `ok T:` retires everything before it; a line lost on the way is refused by its number and
  resent.
- A job ends with a numbered M105 fence: its answer proves every job line before it was taken.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from .history import History, Sent
from .jobfile import JobLine, Progress
from .moves import Tracker
from .protocol import marlin as mp
from .window import Entry, Window

HEATERS_OFF = ("M104 S0", "M140 S0")


@dataclass
class StreamOptions:
    """Tuning of the streamer. Times in seconds, sizes in bytes.

    rx_buffer: the firmware's RX buffer; the window holds rx_buffer - 1 bytes (a ring buffer
    keeps one slot empty). ok_timeout: longest wait for an ok (beyond long commands) before a
    probe. temp_interval: M105 polling or M155 auto-report period. dead_after: silence that
    means the printer stopped answering. lift_mm / lift_feed: head lift on pause and cancel
    (mm, mm/min); z_max: the build volume's top (mm).
    """

    rx_buffer: int = 128
    one_line_at_a_time: bool = False
    ok_timeout: float = 0.5
    temp_interval: float = 2.0
    dead_after: float = 15.0
    handshake_retry: float = 1.0
    handshake_tries: int = 8
    history_size: int = 2048
    lift_mm: float = 5.0
    lift_feed: float = 600.0
    z_max: float = 250.0


@dataclass
class JobState:
    """The job being streamed."""

    name: str
    lines: Iterator[JobLine]
    progress: Progress
    layer_count: int
    started: float
    pending: JobLine | None = None
    exhausted: bool = False
    done_index: int = 0          # job commands acknowledged (a high-water mark)
    layer: int = -1
    fence: int | None = None     # number of the closing M105
    cancelling: bool = False
    final: str | None = None     # "done" | "cancelled" | "failed" once decided
    reason: str = ""
    stats: dict[str, Any] = field(default_factory=dict)


class MarlinStreamer:
    """Feed it with :meth:`receive` (a line) and :meth:`tick` (the time); send what
    :meth:`take_output` returns; handle :meth:`take_events`. Requests: :meth:`start_job`,
    :meth:`pause`, :meth:`resume`, :meth:`cancel`, :meth:`emergency_stop`, :meth:`console`."""

    def __init__(self, options: StreamOptions | None = None) -> None:
        self.opt = options or StreamOptions()
        self.window = Window(self.opt.rx_buffer - 1)
        self.history = History(self.opt.history_size)
        self.moves = Tracker()
        self.state = "disconnected"
        self.phase = ""                 # handshake phase: "sync" | "caps"
        self.caps: dict[str, bool] = {}
        self.firmware: dict[str, str] = {}
        self.temps: dict[str, tuple[float, float | None]] = {}
        self.position: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.job: JobState | None = None
        self.next_n = 1
        self.resend_from: int | None = None   # resend lines resend_from .. next_n - 1
        self.resync: int | None = None        # requested line while a resync is settling
        self.m110_pending = False
        self.host_queue: deque[tuple[str, bool]] = deque()   # (command, console)
        self.console_waiting = 0
        self.last_rx = 0.0
        self.last_ack = 0.0
        self.last_poll = -math.inf
        self.ok_gap = 0.02              # smoothed seconds between acknowledgements
        self.probe_rtt = 0.01           # smoothed round trip of a probe (s)
        self.handshake_at = 0.0
        self.handshake_tries = 0
        self.busy_seen = False
        self.counters: dict[str, int] = {}
        self._out: list[bytes] = []
        self._events: list[tuple[str, dict[str, Any]]] = []
        self._last_progress = -math.inf
        self.now = 0.0
        self.last_busy = -math.inf
        self._bad_resends = 0
        self._resync_from_error = False
        self._since_poll = 0            # job lines sent since the last M105
        self._lossy_until = -math.inf   # faults seen recently: settle the window often
        self._probe_backoff = 1.0
        self._encoded: tuple[int, str, bytes] = (-1, "", b"")   # the last line _room sized

    # ------------------------------------------------------------------ outputs

    def take_output(self) -> bytes:
        """Bytes to write to the port now."""
        out = b"".join(self._out)
        self._out.clear()
        return out

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        """(kind, data) events since the last call (kinds of PrinterEvent)."""
        ev, self._events = self._events, []
        return ev

    def _emit(self, kind: str, **data: Any) -> None:
        self._events.append((kind, data))

    def _count(self, name: str, k: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + k

    def _set_state(self, state: str, reason: str = "") -> None:
        if state != self.state:
            self.state = state
            self._emit("state", state=state, reason=reason)

    # ------------------------------------------------------------------ link events

    def connected(self, now: float) -> None:
        """The port is open: start the handshake (M110 N0, then M115)."""
        self._reset_link()
        self._set_state("connecting")
        self.handshake_tries = 0
        self._out.append(b"\n")  # end whatever partial line a previous host left behind
        self._send_m110(now)

    def _reset_link(self) -> None:
        self.window.clear()
        self.history.clear()
        self.resend_from = self.resync = None
        self.m110_pending = False
        self.console_waiting = 0
        self.next_n = 1

    def _send_m110(self, now: float) -> None:
        self.phase = "sync"
        self.handshake_at = now
        self.handshake_tries += 1
        self.window.clear()
        self._out.append(mp.encode_numbered(0, "M110 N0"))
        self.next_n = 1

    def port_lost(self, now: float, reason: str) -> None:
        """The port vanished: the job fails; nothing can be sent."""
        self._fail_job(f"serial port lost: {reason}", now, safe=False)
        self._reset_link()
        self._out.clear()
        self._set_state("disconnected", reason)

    def receive(self, line: str, now: float) -> None:
        """One line from the firmware."""
        self.now = now
        ev = mp.parse_line(line)
        if ev is None:
            return
        self.last_rx = now
        if self.console_waiting and not isinstance(ev, mp.Temperature | mp.Busy):
            self._emit("console", line=line.strip())
        if isinstance(ev, mp.Ok):
            self._on_ok(ev, now)
        elif isinstance(ev, mp.Resend):
            self._on_resend(ev.n, now)
        elif isinstance(ev, mp.LineError):
            self._count("line_errors")
            if ev.last_line is not None:
                self._on_resend(ev.last_line + 1, now, from_error=True)
        elif isinstance(ev, mp.Busy):
            self.busy_seen = True
            self.last_busy = now
            self._count("busy")
        elif isinstance(ev, mp.Temperature):
            self._on_temps(ev.temps)
        elif isinstance(ev, mp.Start):
            self._on_start(now)
        elif isinstance(ev, mp.Fatal):
            self._fail_job(f"firmware halted: {ev.text}", now, safe=False)
            self._out.append(b"".join(mp.encode_unnumbered(c) for c in HEATERS_OFF))
            self._set_state("error", ev.text)
        elif isinstance(ev, mp.FirmwareInfo):
            self.firmware = dict(ev.fields)
        elif isinstance(ev, mp.Capability):
            self.caps[ev.name] = ev.enabled
        elif isinstance(ev, mp.Position):
            self.position = [ev.x, ev.y, ev.z, ev.e]
        elif isinstance(ev, mp.UnknownCommand):
            self._count("unknown_commands")
            if self.resync is not None:
                self._send_probe(now, after_resync=True)  # most likely the probe, damaged
            self._emit("log", level="warning", text=f"firmware: unknown command {ev.command!r}")
        elif isinstance(ev, mp.ErrorMessage):
            self._emit("log", level="error", text=f"firmware: {ev.text}")
        elif isinstance(ev, mp.Echo | mp.Message) and self.state == "connecting":
            self._emit("log", level="info", text=line.strip())
        self._pump(now)

    def _on_temps(self, temps: dict[str, tuple[float, float | None]]) -> None:
        self.temps.update(temps)
        self._emit("temperature", temps={k: {"actual": a, "target": t}
                                         for k, (a, t) in self.temps.items()})

    def _on_start(self, now: float) -> None:
        self._count("resets")
        if self.job is not None and self.job.final is None:
            self._fail_job("printer reset ('start' received): the job is lost", now, safe=False)
            self._out.append(b"".join(mp.encode_unnumbered(c) for c in HEATERS_OFF))
        self._emit("log", level="warning", text="printer (re)started")
        self._reset_link()
        self._set_state("connecting")
        self.handshake_tries = 0
        self._send_m110(now)

    # ------------------------------------------------------------------ acknowledgements

    def _on_ok(self, ok: mp.Ok, now: float) -> None:
        if ok.temps:
            self._on_temps(ok.temps)
        if self.state == "connecting":
            self._handshake_ok(now)
            return
        gap = now - self.last_ack
        self.last_ack = now
        if self.resync is not None:
            # which line a plain ok belongs to is unknown until the resync probe answers
            if ok.temps:
                retired = self.window.ack_probe()
                self._rtt(retired, now)
                self._retired(retired, proven=False)
                if any(e.after_resync for e in retired):
                    self._probe_backoff = 1.0
                    self._end_resync()
            return
        if 0 < gap < 5.0:
            self.ok_gap += 0.1 * (gap - self.ok_gap)
        if ok.n is not None and not ok.temps:
            retired = self.window.ack_number(ok.n)
            self._retired(retired, proven=bool(retired) and retired[-1].n == ok.n)
        elif ok.temps:
            retired = self.window.ack_probe()
            self._rtt(retired, now)
            self._probe_backoff = 1.0
            self._retired(retired, proven=bool(retired) and retired[-1].code == "M105")
        else:
            self._retired(self.window.ack_plain(), proven=False)

    def _rtt(self, retired: list[Entry], now: float) -> None:
        if retired and retired[-1].probe:
            sample = now - retired[-1].sent_at
            if 0 <= sample < 5.0:
                self.probe_rtt += 0.2 * (sample - self.probe_rtt)

    def _retired(self, entries: list[Entry], proven: bool) -> None:
        job = self.job
        for e in entries:
            if e.console:
                self.console_waiting = max(0, self.console_waiting - 1)
            if e.code == "M110":
                self.m110_pending = False
            if job is not None and e.job_index is not None and e.job_index >= job.done_index:
                job.done_index = e.job_index + 1
        if job is not None and job.fence is not None and any(e.n == job.fence for e in entries):
            if proven and entries[-1].n == job.fence:
                self._finish_job()
            else:
                job.fence = None  # settled but not proven taken: close with another fence

    def _handshake_ok(self, now: float) -> None:
        if self.phase == "sync":
            self.phase = "caps"
            self.handshake_at = now
            self._out.append(mp.encode_numbered(1, "M115"))
            self.next_n = 2
        elif self.phase == "caps":
            self.phase = ""
            self.last_ack = self.last_rx = now
            self._set_state("idle")
            if self.caps.get("AUTOREPORT_TEMP"):
                self.host_queue.append((f"M155 S{max(1, round(self.opt.temp_interval))}", False))

    # ------------------------------------------------------------------ resends

    def _on_resend(self, n: int, now: float, from_error: bool = False) -> None:
        """A resend request (or a line error naming the last good line). The first one of a
        fault starts a resync; its echoes (one per line that was in transit) are ignored."""
        if self.state == "connecting":
            self._send_m110(now)
            return
        if self.resync is not None:
            if n == self.resync or from_error or not self._plausible(n):
                self._count("duplicate_resends")
                return
            if not self._resync_from_error:
                self._count("duplicate_resends")
                return
            # the Resend line after the error that started this resync names the line
        elif not self._plausible(n):
            # a damaged number: ignore it (a real fault repeats with every line that follows)
            self._bad_resends += 1
            self._count("implausible_resends")
            if self._bad_resends >= 5:
                self._fail_job(f"firmware keeps asking for line {n}, which is not in the "
                               f"history (next line {self.next_n})", now, safe=True)
            return
        self._bad_resends = 0
        if not self._resync_from_error:
            self._count("resends")
        self._lossy_until = now + 5.0
        self._resync_from_error = from_error
        self.resync = n
        self.window.drop_from(n)
        self.resend_from = None
        # Nothing goes behind the probes until they are answered: every echo of this fault
        # comes before that answer (and each echo flushes the RX buffer again).
        self._send_probe(now, after_resync=True)
        self._send_probe(now, after_resync=True)  # two: one answer is enough

    def _plausible(self, n: int) -> bool:
        return n == self.next_n or (n < self.next_n and self.history.get(n) is not None)

    def _end_resync(self) -> None:
        n, self.resync = self.resync, None
        self._resync_from_error = False
        if n is not None and n < self.next_n:
            self.resend_from = n

    # ------------------------------------------------------------------ sending

    def _write(self, n: int | None, command: str, now: float, *, job_line: JobLine | None = None,
               console: bool = False, after_resync: bool = False) -> None:
        cached = self._encoded
        if n is not None and cached[0] == n and cached[1] == command:
            data = cached[2]  # built by _room just before
        else:
            data = mp.encode_numbered(n, command) if n is not None \
                else mp.encode_unnumbered(command)
        code = mp.command_code(command)
        self._out.append(data)
        self.window.push(Entry(n, len(data), now, code,
                               job_index=job_line.index if job_line else None,
                               console=console, after_resync=after_resync))
        self._count("bytes_sent", len(data))
        if code == "M110":
            self.m110_pending = True

    def _send_new(self, command: str, now: float, *, job_line: JobLine | None = None,
                  console: bool = False) -> None:
        n = self.next_n
        if mp.command_code(command) == "M110":
            command = f"M110 N{n}"  # keep the host's numbering
        self.next_n += 1
        self.history.add(n, Sent(command, job_line.index if job_line else None, console))
        self._write(n, command, now, job_line=job_line, console=console)
        if console:
            self.console_waiting += 1

    def _send_poll(self, now: float) -> None:
        """A numbered M105: temperatures, and its `ok T:` settles everything before it."""
        self._count("polls")
        self._send_new("M105", now)
        self._since_poll = 0

    def _send_probe(self, now: float, after_resync: bool = False) -> None:
        """An M105 probe: numbered when numbered lines may go (the firmware then also checks
        that no line before it was lost), else unnumbered (during a resync)."""
        self._count("probes")
        if after_resync or self.resend_from is not None or self.m110_pending:
            self._write(None, "M105", now, after_resync=after_resync)
        else:
            self._send_new("M105", now)
        self._since_poll = 0

    def _room(self, command: str, n: int | None) -> bool:
        if self.opt.one_line_at_a_time:
            return len(self.window) == 0
        if n is None:
            return self.window.fits(len(command) + 1)
        data = mp.encode_numbered(n, command)
        self._encoded = (n, command, data)  # _write sends these bytes if this line goes
        return self.window.fits(len(data))

    def _pump(self, now: float) -> None:
        """Send whatever may go now, in priority order: resends, host commands, job lines."""
        if self.state not in ("idle", "printing", "paused") or self.resync is not None:
            return
        while not self.m110_pending:
            if self.resend_from is not None:
                n = self.resend_from
                sent = self.history.get(n)
                if sent is None:
                    self._fail_job(f"line {n} to resend is no longer in the history", now,
                                   safe=True)
                    self.resend_from = None
                    return
                if not self._room(sent.command, n):
                    return
                self._write(n, sent.command, now, console=sent.console,
                            job_line=JobLine(sent.job_index, 0, sent.command, -1)
                            if sent.job_index is not None else None)
                self._count("lines_resent")
                self.resend_from = n + 1 if n + 1 < self.next_n else None
                continue
            if self.host_queue:
                cmd, console = self.host_queue[0]
                if not self._room(cmd, self.next_n):
                    return
                self.host_queue.popleft()
                self._send_new(cmd, now, console=console)
                continue
            if not self._job_line(now):
                return

    def _job_line(self, now: float) -> bool:
        """Send the next job line if one may go; False when nothing was sent."""
        job = self.job
        if job is None or job.final is not None:
            return False
        if not job.cancelling and self.state == "printing" and job.pending is None \
                and not job.exhausted:
            job.pending = next(job.lines, None)
            job.exhausted = job.pending is None
        if job.cancelling or job.exhausted:
            if job.fence is None and self._room("M105", self.next_n):
                job.fence = self.next_n
                self._send_poll(now)
            return False
        if self.state != "printing" or job.pending is None:
            return False
        line = job.pending
        if not self._room(line.command, self.next_n):
            return False
        job.pending = None
        job.layer = max(job.layer, line.layer)
        self.moves.feed_line(line.command)
        self._send_new(line.command, now, job_line=line)
        self._since_poll += 1
        if self._since_poll >= 8 and now < self._lossy_until and self.window.probes() == 0:
            self._send_probe(now)  # oks get lost on this link: settle the count often
        return True

    # ------------------------------------------------------------------ timers

    def probe_delay(self) -> float:
        """How long an acknowledgement may be late before a probe goes out (s): a few times
        the recent gap between oks or the probes' round trip, at most `ok_timeout`."""
        if self.resync is not None:
            return min(self.opt.ok_timeout, max(0.004, 4.0 * self.probe_rtt))
        return min(self.opt.ok_timeout, max(0.01, 6.0 * self.ok_gap, 4.0 * self.probe_rtt))

    def tick(self, now: float) -> None:
        """Handle timers: handshake retries, lost oks, silence, temperature polling, progress."""
        self.now = now
        if self.state == "connecting":
            if now - self.handshake_at > self.opt.handshake_retry:
                if self.handshake_tries >= self.opt.handshake_tries:
                    self._set_state("error", "no answer from the printer")
                    return
                self._send_m110(now)
            return
        if self.state not in ("idle", "printing", "paused"):
            return
        oldest = self.window.oldest()
        if oldest is not None:
            long_cmd = oldest.code in mp.LONG_COMMANDS
            waited = now - max(self.last_ack, oldest.sent_at)
            # the oldest line has left the RX buffer (it is running, queued or lost): a probe
            # may use its room
            room = self.window.nbytes - oldest.nbytes + 16 <= self.window.capacity
            overdue = waited > self.probe_delay()
            if self.resync is not None or (not long_cmd and overdue and (
                    room or waited > 4 * self.probe_delay())):
                self._reprobe(now)
            limit = self.opt.dead_after + 2.0 * self.moves.longest_recent()
            if long_cmd:
                limit += self._long_allowance(oldest)
            quiet = now - max(self.last_ack, self.last_busy, oldest.sent_at)
            if now - self.last_rx > limit or (not long_cmd and quiet > limit):
                self._fail_job(f"printer not responding (no acknowledgement for {quiet:.0f} s)",
                               now, safe=True)
                self.window.clear()
                self.resync = self.resend_from = None
        poll_due = not self.caps.get("AUTOREPORT_TEMP") \
            and now - self.last_poll > self.opt.temp_interval
        if poll_due and self.window.probes() == 0 and self.resync is None \
                and not self.m110_pending and self._room("M105", self.next_n):
            self.last_poll = now
            self._send_poll(now)
        self._pump(now)
        self._progress(now, force=False)

    def _reprobe(self, now: float) -> None:
        """Acknowledgements are overdue (or a resync waits): send a probe. One at a time; an
        unanswered one is given up after a growing delay and replaced."""
        mine = [e for e in self.window.entries
                if e.probe and (e.after_resync or self.resync is None)]
        delay = self.probe_delay()
        if mine:
            if now - max(mine[-1].sent_at, self.last_rx) <= delay * self._probe_backoff:
                return
            self._probe_backoff = min(self._probe_backoff * 2.0,
                                      4.0 if self.resync is not None else 32.0)
            self.window.remove(mine[0])
            self._count("lost_replies")
            if self.job is not None and mine[0].n is not None and mine[0].n == self.job.fence:
                self.job.fence = None
        elif now - self.last_rx <= delay and self.resync is None:
            return
        self._count("timeouts")
        self._lossy_until = now + 5.0
        n = self.next_n
        self._send_probe(now, after_resync=self.resync is not None)
        job = self.job
        if job is not None and job.fence is None and self.next_n == n + 1 and job.final is None \
                and (job.cancelling or (job.exhausted and job.pending is None)):
            job.fence = n  # the numbered probe closes the job as well

    def _long_allowance(self, e: Entry) -> float:
        if e.code == "G4":
            return 3600.0 if self.busy_seen else 600.0
        if e.code in ("M0", "M1", "M600"):
            return math.inf
        return 600.0 if self.busy_seen else 1800.0

    def next_deadline(self, now: float) -> float:
        """When :meth:`tick` should run next at the latest (s, caller's clock)."""
        return now + min(0.05, max(0.01, self.probe_delay() / 2))

    # ------------------------------------------------------------------ requests

    def start_job(self, name: str, lines: Iterator[JobLine], progress: Progress,
                  layer_count: int, now: float) -> None:
        """Begin streaming `lines` (the caller checked that the printer is idle)."""
        if self.state != "idle":
            raise RuntimeError(f"printer is {self.state}, not idle")
        self.now = now
        self.job = JobState(name, lines, progress, layer_count, now)
        self.resend_from = self.resync = None
        self.counters = {}
        self.moves = Tracker()
        self._set_state("printing")
        self._progress(now, force=True)
        self._pump(now)

    def pause(self, now: float) -> None:
        """Stop feeding the job and lift the head (when the job is in absolute Z)."""
        if self.state != "printing" or self.job is None:
            return
        self._set_state("paused")
        self.host_queue.extend((c, False) for c in self.moves.lift(self.opt.lift_mm,
                                                                   self.opt.z_max,
                                                                   self.opt.lift_feed))
        self._pump(now)

    def resume(self, now: float) -> None:
        """Lower the head back and go on with the job."""
        if self.state != "paused" or self.job is None:
            return
        self.host_queue.extend((c, False) for c in self.moves.lower(self.opt.lift_feed))
        self._set_state("printing")
        self._pump(now)

    def cancel(self, now: float) -> None:
        """Stop the job: heaters off, head lifted; the job ends "cancelled"."""
        job = self.job
        if job is None or job.final is not None:
            return
        job.cancelling = True
        job.pending = None
        job.fence = None
        cmds = [*HEATERS_OFF, "M107", *self.moves.lift(self.opt.lift_mm, self.opt.z_max,
                                                        self.opt.lift_feed), "M84"]
        self.host_queue.extend((c, False) for c in cmds)
        self._set_state("printing")
        self._pump(now)

    def emergency_stop(self, now: float) -> None:
        """M112 at once, ahead of everything (the firmware's emergency parser acts on it as it
        arrives where it has one); the job fails."""
        self._out.append(b"M112\n")
        self._fail_job("emergency stop", now, safe=False)
        self.host_queue.clear()
        self.resend_from = None
        self._set_state("error", "emergency stop")

    def console(self, command: str, now: float) -> None:
        """A command typed by hand: sent numbered between job lines; replies as console events."""
        cmd = mp.strip_comment(command)
        if not cmd:
            return
        if mp.command_code(cmd) == "M112":
            self.emergency_stop(now)
            return
        self.host_queue.append((cmd, True))
        self._pump(now)

    # ------------------------------------------------------------------ job end

    def _progress(self, now: float, force: bool) -> None:
        job = self.job
        if job is None or job.final is not None or (
                not force and now - self._last_progress < 0.25):
            return  # none after job_done: it would be stale
        self._last_progress = now
        self._emit("progress", **self.job_status(now))

    def job_status(self, now: float) -> dict[str, Any]:
        """The `job` part of PrinterStatus."""
        job = self.job
        if job is None:
            return {}
        elapsed = now - job.started
        return {
            "name": job.name, "lines_sent": job.done_index, "lines_total": job.progress.total,
            "layer": job.layer, "layer_count": job.layer_count,
            "progress": job.progress.fraction(job.done_index), "elapsed_s": elapsed,
            "remaining_s": job.progress.remaining_s(job.done_index, elapsed),
            "filament_mm": self.moves.filament_mm,
        }

    def _finish_job(self) -> None:
        job = self.job
        if job is None or job.final is not None:
            return
        if job.cancelling:
            self._close_job("cancelled", "cancelled by request")
        else:
            job.done_index = job.progress.total
            self._close_job("done", "")

    def _fail_job(self, reason: str, now: float, safe: bool) -> None:
        """Fail the job; `safe` sends heaters-off and a head lift at once, unnumbered (the board
        has not reset, so it still knows where the head is; numbered lines may be refused when
        the failure is one of numbering); otherwise the caller sends heaters-off only, or
        nothing when the port is gone."""
        job = self.job
        if job is None or job.final in ("done", "cancelled", "failed"):
            return
        job.pending = None
        self.host_queue.clear()
        if safe:
            cmds = [*HEATERS_OFF, *self.moves.lift(self.opt.lift_mm, self.opt.z_max,
                                                   self.opt.lift_feed)]
            self._out.append(b"".join(mp.encode_unnumbered(c) for c in cmds))
            self._count("bytes_sent", sum(len(c) + 1 for c in cmds))
        self._close_job("failed", reason)

    def _close_job(self, final: str, reason: str) -> None:
        job = self.job
        assert job is not None
        job.reason = reason
        job.stats = self.job_stats()
        elapsed = max(self.now - job.started, 1e-9)
        job.stats["elapsed_s"] = round(elapsed, 3)
        job.stats["lines_per_s"] = round(job.stats["lines"] / elapsed, 1)
        self._progress(self.now, force=True)  # the last one, before job_done
        job.final = final
        self._emit("job_done", state=final, reason=reason, stats=job.stats)
        if self.state in ("printing", "paused"):
            self._set_state("idle")

    def job_stats(self) -> dict[str, Any]:
        """Counters of the current job (lines, resends, timeouts...)."""
        job = self.job
        stats: dict[str, Any] = dict(self.counters)
        if job is not None:
            stats["lines"] = job.done_index
            stats["lines_total"] = job.progress.total
        for k in ("resends", "timeouts", "duplicate_resends", "line_errors", "probes"):
            stats.setdefault(k, 0)
        return stats
