"""Marlin 2.1 firmware model, sans-I/O: bytes in, bytes out, the clock passed in.

`MarlinCore.receive(data, now)` takes bytes from the host, `step(now)` lets time pass,
`take_output()` returns what the firmware printed and `next_deadline()` says when to call
`step` again. `now` is real monotonic seconds; simulated durations (moves, dwell, heating,
keepalive) are multiplied by `time_scale` (0 = instant).

What is modelled, following Marlin's queue.cpp (GCodeQueue::get_serial_commands):
- a `rx_buffer`-byte RX ring (128 by default): bytes arriving while it is full are lost;
- characters are read from the ring into the line buffer only while the 4-line command buffer
  has room; `;` starts a comment, a line is cut at MAX_CMD_SIZE - 1 = 95 characters, backspace
  erases, an empty line is ignored (no ok);
- a line that starts with `N` is checked: a number equal to last or last - 1 is a duplicate in
  transit and is dropped silently; any other wrong number, a bad checksum or a missing checksum
  give `Error:<msg>, Last Line: <n>`, flush the RX ring, then `Resend: <n+1>` and `ok` (no ok with
  the resend-no-ok variant). M110 takes its own N (set when the line arrives, again when run).
  A line that does not start with N is executed unchecked;
- `ok` once a command is processed; a G0/G1 is processed when it enters the 16-block planner
  (15 usable), so oks slow down when the planner is full; ADVANCED_OK adds `N<n> P<p> B<b>`;
- `echo:busy: processing` every M113 interval (2 s) while a command takes long;
- with EMERGENCY_PARSER, M112/M108/M410 act the moment their bytes arrive, even when the buffers
  are full; without it M112 acts when the line is read from the RX ring.
"""

from __future__ import annotations

import math
import re
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any

from .faults import Faults, FaultSpec
from .planner import Planner
from .thermal import Heater

ERR_LINE_NO = "Line Number is not Last Line Number+1, Last Line: "
ERR_CHECKSUM = "checksum mismatch, Last Line: "
ERR_NO_CHECKSUM = "No Checksum with line number, Last Line: "
KILLED = "Error:Printer halted. kill() called!"
BUSY = "echo:busy: processing"
FIRMWARE = "Marlin 2.1.2.1"

TEMP_WINDOW_C = 1.0  # Marlin TEMP_WINDOW / TEMP_BED_WINDOW
RESIDENCY_S = 10.0  # TEMP_RESIDENCY_TIME / TEMP_BED_RESIDENCY_TIME
HOMING_S = 4.0  # simulated duration of G28
DEFAULT_FEED_MM_S = 25.0  # Marlin's initial feedrate (1500 mm/min)
MAX_FEED_MM_S = (300.0, 300.0, 5.0, 25.0)  # DEFAULT_MAX_FEEDRATE X, Y, Z, E
STEPS_PER_MM = (80.0, 80.0, 400.0, 93.0)

# Commands accepted with no effect beyond the ok (settings, fans, messages, steppers...).
_ACCEPTED = {
    ("M", n) for n in (17, 18, 84, 85, 92, 106, 107, 117, 118, 73, 75, 76, 77, 80, 81, 82, 83,
                       149, 200, 201, 203, 204, 205, 206, 207, 208, 209, 211, 218, 220, 221,
                       280, 300, 301, 302, 304, 420, 500, 501, 502, 851, 900)
} | {("G", n) for n in (21, 90, 91, 92)} | {("T", 0)}

# GCODE_CASE_INSENSITIVE (on by default in Marlin 2.1): `g1 x10` is `G1 X10`.
_WORD = re.compile(r"([A-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))", re.IGNORECASE)
_CODE = re.compile(r"\s*([GMT])\s*(\d+)", re.IGNORECASE)
_EOL_SPLIT = re.compile(rb"[\r\n]")

Wait = Generator[float, None, None]  # a command handler yields the real time it wants to wake at


def checksum(text: str) -> int:
    """Marlin's checksum: XOR of the bytes (latin-1) of `text`."""
    cs = 0
    for b in text.encode("latin-1", "replace"):
        cs ^= b
    return cs


def strtol(text: str) -> int:
    """C's strtol(text, NULL, 10): leading blanks, optional sign, digits; 0 when there are none."""
    m = re.match(r"\s*([-+]?\d+)", text)
    return int(m.group(1)) if m else 0


def strip_line(text: str) -> str:
    """The command as Marlin's parser sees it: without leading `N<n>` and the `*checksum`."""
    s = text.strip()
    m = re.match(r"N[-+]?\d+\s*", s)
    if m:
        s = s[m.end():]
    star = s.find("*")
    if star >= 0:
        s = s[:star]
    return s.strip()


@dataclass
class MarlinConfig:
    """Firmware build options and machine limits.

    workspace: (min, max) per axis in mm (software endstops: moves are clamped to it);
    reach: optional test of a point (mm) that an arm can reach (Marlin mode of the Dobot);
    home: where G28 leaves the head (mm); time_scale multiplies simulated durations.
    """

    time_scale: float = 1.0
    advanced_ok: bool = False
    emergency_parser: bool = True
    rx_buffer: int = 128
    bufsize: int = 4
    block_buffer: int = 16
    max_cmd_size: int = 96
    keepalive_s: float = 2.0
    workspace: tuple[tuple[float, float], ...] = ((0.0, 220.0), (0.0, 220.0), (0.0, 250.0))
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reach: Callable[[float, float, float], bool] | None = None
    machine_type: str = "3D Printer"
    kinematics: str = "Cartesian"
    hotend_tau_s: float = 12.0
    bed_tau_s: float = 25.0


@dataclass
class _Line:
    """A command in the command buffer: the raw line and its number (None if unnumbered)."""

    raw: str
    n: int | None


@dataclass
class _Stats:
    lines_received: int = 0
    commands: int = 0
    unnumbered: int = 0
    oks: int = 0
    duplicates_dropped: int = 0
    errors: dict[str, int] = field(default_factory=lambda: {
        "line_number": 0, "checksum": 0, "no_checksum": 0})
    resends: int = 0
    rx_overflow_bytes: int = 0
    rx_flushed_bytes: int = 0
    truncated_lines: int = 0
    unknown_commands: int = 0
    clamped_moves: int = 0
    unreachable_moves: int = 0
    busy_messages: int = 0
    resets: int = 0
    max_rx_fill: int = 0


class MarlinCore:
    """The Marlin firmware state machine (see the module docstring)."""

    def __init__(self, config: MarlinConfig, faults: Faults | None = None,
                 log: Callable[[dict[str, Any]], None] | None = None, now: float = 0.0) -> None:
        self.cfg = config
        self.faults = faults or Faults(FaultSpec())
        self._log = log
        self.t0 = now
        self.stats = _Stats()
        self.request: str | None = None  # "disconnect" when the port should vanish
        self._commands_started = 0
        self._out: list[str] = []
        self.hotend = Heater(config.hotend_tau_s)
        self.bed = Heater(config.bed_tau_s)
        self._sim_now = 0.0
        self._last_now = now
        self._reset_state(now)

    # ----------------------------------------------------------------- state
    def _reset_state(self, now: float) -> None:
        self.rx = bytearray()
        self._line = bytearray()
        self._eol_state = False  # inside a comment or after an overflow
        self._esc = False
        self._ep_line = bytearray()
        self.cmdq: deque[_Line] = deque()
        self.last_n = 0
        self.planner = Planner(self.cfg.block_buffer, self.cfg.time_scale)
        self.pos = list(self.cfg.home)  # an arm boots at its home pose
        self.e = 0.0
        self.feed_mm_s = DEFAULT_FEED_MM_S
        self.relative = False
        self.e_relative = False
        self.halted = False
        self.keepalive_s = self.cfg.keepalive_s
        self.autoreport_s = 0.0
        self._next_autoreport: float | None = None
        self._current: Wait | None = None
        self._wake: float | None = None
        self._next_busy = math.inf
        self._wait_heating = False
        self._rest: tuple[bytes, int] = (b"", 0)
        self._now = now
        self.hotend.reset()
        self.bed.reset()

    def boot(self, now: float) -> None:
        """Power-on or reset: clear every buffer and print the boot banner."""
        self._advance_thermal(now)
        self._reset_state(now)
        self.stats.resets += 1
        self._emit("start")
        self._emit(f"echo:{FIRMWARE}")
        self._emit("echo: Last Updated: 2023-05-25 | Author: (camber simulator)")
        self._emit("echo: Compiled: Jan  1 2026")
        self._emit("echo: Free Memory: 4096  PlannerBufferBytes: 1568")
        self._emit("echo:Hardcoded Default Settings Loaded")
        self._emit("echo:; Steps per unit:")
        self._emit("echo: M92 X80.00 Y80.00 Z400.00 E93.00")

    # ------------------------------------------------------------- host side
    def receive(self, data: bytes, now: float) -> None:
        """Bytes arriving from the host at `now` (already on the wire: no pacing here).

        A delivery counts as arrived at once: while no command is running and the command buffer
        has room the main loop reads it line by line; the rest waits in the RX ring, and what
        does not fit there is lost. Then the buffered commands run.
        """
        self.step(now)
        if self.halted or not data:
            return
        data = self.faults.corrupt(data, "in")
        self._emergency_scan(data, now)
        if self.halted:
            return
        cfg = self.cfg
        i, n = 0, len(data)
        while i < n:
            if self.rx or self._current is not None or len(self.cmdq) >= cfg.bufsize:
                take = min(cfg.rx_buffer - len(self.rx), n - i)
                if take <= 0:
                    self.stats.rx_overflow_bytes += n - i
                    break
                self.rx += data[i:i + take]
                self.stats.max_rx_fill = max(self.stats.max_rx_fill, len(self.rx))
                i += take
                continue
            # The main loop reads each character as it arrives.
            j = i
            while j < n and data[j] not in (10, 13):
                j += 1
            self._stream_chars(data[i:j])
            if j >= n:
                break
            self._rest = (data, j + 1)
            i = j + 1 + self._line_done(now)
        self._run(now)

    def _stream_chars(self, chunk: bytes) -> None:
        """process_stream_char for a run of non-EOL characters."""
        line = self._line
        limit = self.cfg.max_cmd_size - 1
        if self._eol_state:
            return
        if (not self._esc and len(line) + len(chunk) < limit and b";" not in chunk
                and b"\\" not in chunk and b"\x08" not in chunk):
            line += chunk  # the common case: plain characters
            return
        for c in chunk:
            if self._eol_state:
                return
            if self._esc:
                self._esc = False
            elif c == 0x5C:  # backslash quotes the next character (kept in the buffer)
                self._esc = True
            elif c == 0x3B:  # ';' comment to the end of the line
                self._eol_state = True
                return
            if c == 0x08:
                if line:
                    line.pop()
                continue
            line.append(c)
            if len(line) >= limit:
                self._eol_state = True
                self.stats.truncated_lines += 1
                return

    def _pump(self, now: float) -> None:
        """get_serial_commands: read the RX ring while the command buffer has room."""
        rx = self.rx
        while rx and len(self.cmdq) < self.cfg.bufsize and not self.halted:
            k = 0
            while k < len(rx) and rx[k] not in (10, 13):
                k += 1
            self._stream_chars(bytes(rx[:k]))
            if k == len(rx):
                rx.clear()
                return
            del rx[:k + 1]
            self._rest = (b"", 0)
            self._line_done(now)

    def _emergency_scan(self, chunk: bytes, now: float) -> None:
        """EMERGENCY_PARSER: M112, M108 and M410 act as their bytes arrive."""
        if not self.cfg.emergency_parser:
            return
        parts = _EOL_SPLIT.split(bytes(self._ep_line) + chunk)
        tail = parts.pop()  # the line still arriving
        self._ep_line = bytearray(tail[:16])
        for part in parts:
            if b"M1" not in part and b"M4" not in part:
                continue
            text = part.decode("latin-1").lstrip(" ")
            m = re.match(r"N\d+\s*", text)
            if m:
                text = text[m.end():]
            if text.startswith("M112"):
                self._kill(now)
                return
            if text.startswith("M108"):
                self._wait_heating = False
            elif text.startswith("M410"):
                self.planner.clear(now)

    # ------------------------------------------------------- line processing
    def _line_done(self, now: float) -> int:
        """A line end was read: check numbering and checksum, queue the command.

        Returns how many further bytes of the current delivery were flushed with the RX ring.
        """
        raw = self._line.decode("latin-1")
        self._line = bytearray()
        self._eol_state = False
        self._esc = False
        if not raw:
            return 0  # an empty line: no ok
        self.stats.lines_received += 1
        command = raw.lstrip(" ")
        n: int | None = None
        if command.startswith("N"):
            npos = 0
            is_m110 = "M110" in command
            if is_m110:
                n2 = command.find("N", 4)
                if n2 >= 0:
                    npos = n2
            gcode_n = strtol(command[npos + 1:])
            if gcode_n != self.last_n + 1 and not is_m110:
                if self.last_n - 1 <= gcode_n <= self.last_n:
                    self.stats.duplicates_dropped += 1
                    return 0
                return self._line_error(ERR_LINE_NO, "line_number", now)
            apos = command.rfind("*")
            if apos < 0:
                return self._line_error(ERR_NO_CHECKSUM, "no_checksum", now)
            if strtol(command[apos + 1:]) != checksum(command[:apos]):
                return self._line_error(ERR_CHECKSUM, "checksum", now)
            if self.faults.hit(self.faults.spec.resend, "resend"):
                return self._line_error(ERR_CHECKSUM, "checksum", now)
            self.last_n = gcode_n
            n = gcode_n
        else:
            self.stats.unnumbered += 1
        if not self.cfg.emergency_parser and command.startswith("M112"):
            self._kill(now)
            return 0
        self.cmdq.append(_Line(raw=command, n=n))
        return 0

    def _line_error(self, message: str, kind: str, now: float) -> int:
        """gcode_line_error: report, flush the RX ring, request the resend."""
        self.stats.errors[kind] += 1
        self._emit(f"Error:{message}{self.last_n}")
        flushed = len(self.rx)
        self.rx.clear()
        # Bytes of this delivery behind the bad line were in the ring too (up to its size).
        data, start = self._rest
        extra = min(max(0, len(data) - start), self.cfg.rx_buffer)
        self.stats.rx_flushed_bytes += flushed + extra
        self._emit(f"Resend: {self.last_n + 1}")
        self.stats.resends += 1
        if not self.faults.spec.resend_no_ok:
            self._ok_plain()
        return extra

    # ------------------------------------------------------------- execution
    def _run(self, now: float) -> None:
        """Execute commands from the buffer until one has to wait (or none is left)."""
        while not self.halted:
            if self._current is None:
                self._pump(now)
                if not self.cmdq:
                    return
                line = self.cmdq[0]
                self._commands_started += 1
                spec = self.faults.spec
                if spec.reset_at is not None and self._commands_started == spec.reset_at:
                    self.boot(now)
                    return
                if (spec.disconnect_at is not None
                        and self._commands_started == spec.disconnect_at):
                    self.request = "disconnect"
                    self.cmdq.clear()
                    return
                self._current = self._execute(line, now)
                self._next_busy = now + self.keepalive_s * self.cfg.time_scale
            self._now = now
            try:
                wake = next(self._current)
            except StopIteration:
                self._current = None
                self._wake = None
                if self.cmdq:
                    self.cmdq.popleft()
                self._pump(now)
                continue
            self._wake = wake
            if self.keepalive_s > 0 and self.cfg.time_scale > 0 and now >= self._next_busy:
                self._emit(BUSY)
                self.stats.busy_messages += 1
                self._next_busy = now + self.keepalive_s * self.cfg.time_scale
            return

    def step(self, now: float) -> None:
        """Let time pass to `now`: heaters, planner, waiting commands, auto-reports."""
        self._advance_thermal(now)
        if self.halted:
            return
        if self._next_autoreport is not None and now >= self._next_autoreport:
            self._emit(self._temps_line())
            self._next_autoreport = now + self._autoreport_period()
        if self._current is None:
            due = bool(self.cmdq or self.rx)
        else:
            due = self._wake is None or now >= self._wake or now >= self._next_busy
        if due:
            self._run(now)

    def next_deadline(self) -> float | None:
        """The next real time at which `step` has something to do (None: only input matters)."""
        times = []
        if self.halted:
            return None
        if self._current is not None:
            if self._wake is not None:
                times.append(self._wake)
            if self.keepalive_s > 0 and self.cfg.time_scale > 0:
                times.append(self._next_busy)
        if self._next_autoreport is not None:
            times.append(self._next_autoreport)
        return min(times) if times else None

    def take_output(self) -> bytes:
        """Everything printed since the last call (corrupted per the faults)."""
        if not self._out:
            return b""
        data = ("\n".join(self._out) + "\n").encode("latin-1", "replace")
        self._out.clear()
        return self.faults.corrupt(data, "out")

    # --------------------------------------------------------------- helpers
    def _emit(self, text: str) -> None:
        self._out.append(text)

    def _ok_plain(self) -> None:
        if self.faults.hit(self.faults.spec.drop_ok, "drop_ok"):
            return
        self.stats.oks += 1
        self._emit("ok")

    def _ok(self, line: _Line, now: float) -> None:
        if self.faults.hit(self.faults.spec.drop_ok, "drop_ok"):
            return
        self.stats.oks += 1
        if not self.cfg.advanced_ok:
            self._emit("ok")
            return
        n = f" N{line.n}" if line.n is not None else ""
        free_buf = self.cfg.bufsize - len(self.cmdq)
        self._emit(f"ok{n} P{self.planner.moves_free(now)} B{free_buf}")

    def _sim_time(self, now: float) -> float:
        scale = self.cfg.time_scale
        if scale <= 0:
            return math.inf
        return (now - self.t0) / scale

    def _advance_thermal(self, now: float) -> None:
        sim = self._sim_time(now)
        self.hotend.advance_to(sim)
        self.bed.advance_to(sim)
        if math.isinf(sim):
            self.hotend.sim_time = self.bed.sim_time = 0.0

    def _temps_line(self) -> str:
        h, b = self.hotend, self.bed
        return (f" T:{h.temp:.2f} /{h.target:.2f} B:{b.temp:.2f} /{b.target:.2f}"
                f" @:{h.power()} B@:{b.power()}")

    def _autoreport_period(self) -> float:
        scale = self.cfg.time_scale if self.cfg.time_scale > 0 else 1.0
        return self.autoreport_s * scale

    def _kill(self, now: float) -> None:
        """kill(): heaters off, motion stopped, one error line, then silence until reset."""
        self._emit(KILLED)
        self.halted = True
        self.hotend.set_target(0)
        self.bed.set_target(0)
        self.planner.clear(now)
        self.cmdq.clear()
        self.rx.clear()
        self._current = None
        self._wake = None

    def _record(self, line: _Line, text: str, now: float, **extra: Any) -> None:
        self.stats.commands += 1
        if self._log is not None:
            rec: dict[str, Any] = {
                "cmd": text, "t": round(now - self.t0, 4),
                "pos": [round(v, 4) for v in self.pos], "e": round(self.e, 5), "n": line.n,
            }
            rec.update(extra)
            self._log(rec)

    def summary(self) -> dict[str, Any]:
        """Counters for the summary record."""
        s = self.stats
        out: dict[str, Any] = dict(s.__dict__)
        out["errors"] = dict(s.errors)
        out["faults"] = dict(self.faults.counts)
        out["halted"] = self.halted
        out["last_line"] = self.last_n
        out["pos"] = [round(v, 4) for v in self.pos]
        out["e"] = round(self.e, 5)
        out["planner_blocks"] = self.planner.blocks_total
        return out

    # --------------------------------------------------------------- G-code
    def _execute(self, line: _Line, now: float) -> Wait:
        """Run one command (a generator: it yields the real time it wants to wake at)."""
        text = strip_line(line.raw)
        spec = self.faults.spec
        if self.faults.hit(spec.busy, "busy_storm"):
            yield from self._busy_storm()
        m = _CODE.match(text)
        if not m:
            if text:
                self.stats.unknown_commands += 1
                self._emit(f'echo:Unknown command: "{text}"')
            self._record(line, text, self._now)
            self._ok(line, self._now)
            return
        letter, code = m.group(1).upper(), int(m.group(2))
        params = {k.upper(): float(v) for k, v in _WORD.findall(text[m.end():])}
        handler = getattr(self, f"_{letter}{code}", None)
        extra: dict[str, Any] = {}
        if handler is not None:
            result = yield from handler(params, text)
            if result == "no_ok":
                self._record(line, text, self._now)
                return
            if isinstance(result, dict):
                extra = result
        elif (letter, code) not in _ACCEPTED:
            self.stats.unknown_commands += 1
            self._emit(f'echo:Unknown command: "{text}"')
        if self.halted:
            self._record(line, text, self._now)
            return
        self._record(line, text, self._now, **extra)
        self._ok(line, self._now)

    def _busy_storm(self) -> Wait:
        scale = self.cfg.time_scale
        if scale <= 0:
            for _ in range(self.faults.rng.randint(1, 3)):
                self._emit(BUSY)
                self.stats.busy_messages += 1
            return
        end = self._now + self.faults.rng.uniform(2.0, 6.0) * scale
        while self._now < end:
            yield end

    def _synchronize(self) -> Wait:
        """planner.synchronize(): wait until every queued move has run."""
        while True:
            idle = self.planner.idle_at(self._now)
            if idle <= self._now:
                return
            yield idle

    def _G0(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        return (yield from self._G1(p, text))

    def _G1(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        while self.planner.moves_free(self._now) <= 0:
            end = self.planner.next_end(self._now)
            yield end if end is not None else self._now
        if "F" in p and p["F"] > 0:
            self.feed_mm_s = p["F"] / 60.0
        target = list(self.pos)
        for axis, key in enumerate("XYZ"):
            if key in p:
                target[axis] = (target[axis] + p[key]) if self.relative else p[key]
        new_e = self.e
        if "E" in p:
            new_e = self.e + p["E"] if (self.relative or self.e_relative) else p["E"]
        clamped = False
        for axis in range(3):
            lo, hi = self.cfg.workspace[axis]
            v = min(hi, max(lo, target[axis]))
            if v != target[axis]:
                clamped = True
                target[axis] = v
        extra: dict[str, Any] = {}
        if clamped:
            self.stats.clamped_moves += 1
            extra["clamped"] = True
        if self.cfg.reach is not None and not self.cfg.reach(*target):
            self.stats.unreachable_moves += 1
            self._emit("echo:Unreachable destination")
            return {"unreachable": True}
        deltas = [target[a] - self.pos[a] for a in range(3)] + [new_e - self.e]
        dist = math.sqrt(sum(d * d for d in deltas[:3]))
        length = dist if dist > 1e-9 else abs(deltas[3])
        if length > 1e-9:
            duration = length / self.feed_mm_s
            for d, vmax in zip(deltas, MAX_FEED_MM_S, strict=True):
                duration = max(duration, abs(d) / vmax)
            self.planner.add(self._now, duration)
        self.pos = target
        self.e = new_e
        return extra

    def _G4(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        yield from self._synchronize()
        seconds = p.get("S", 0.0) + p.get("P", 0.0) / 1000.0
        end = self._now + seconds * self.cfg.time_scale
        while self._now < end:
            yield end
        return None

    def _G28(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        yield from self._synchronize()
        end = self._now + HOMING_S * self.cfg.time_scale
        while self._now < end:
            yield end
        axes = [a for a, k in enumerate("XYZ") if k in p] or [0, 1, 2]
        for a in axes:
            self.pos[a] = self.cfg.home[a]
        return None

    def _G90(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.relative = False
        self.e_relative = False
        return None
        yield  # pragma: no cover

    def _G91(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.relative = True
        return None
        yield  # pragma: no cover

    def _M82(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.e_relative = False
        return None
        yield  # pragma: no cover

    def _M83(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.e_relative = True
        return None
        yield  # pragma: no cover

    def _G92(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        for axis, key in enumerate("XYZ"):
            if key in p:
                self.pos[axis] = p[key]
        if "E" in p:
            self.e = p["E"]
        if not p:
            self.pos = [0.0, 0.0, 0.0]
            self.e = 0.0
        return None
        yield  # pragma: no cover

    def _M400(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        yield from self._synchronize()
        return None

    def _M104(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        if "S" in p:
            self.hotend.set_target(p["S"])
        return None
        yield  # pragma: no cover

    def _M140(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        if "S" in p:
            self.bed.set_target(p["S"])
        return None
        yield  # pragma: no cover

    def _M109(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        return (yield from self._wait_heater(self.hotend, p))

    def _M190(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        return (yield from self._wait_heater(self.bed, p))

    def _wait_heater(self, heater: Heater, p: dict[str, float]) -> Generator[float, None, Any]:
        """M109/M190: set the target, then wait (S: only when heating; R: either way),
        printing ` T:... W:<s>` once a simulated second, residency 10 s within 1 degree C."""
        if "S" in p:
            heater.set_target(p["S"])
            wait_cooling = False
        elif "R" in p:
            heater.set_target(p["R"])
            wait_cooling = True
        else:
            return None
        if heater.target <= 0:
            return None
        self._advance_thermal(self._now)
        if not wait_cooling and heater.temp >= heater.target:
            return None
        scale = self.cfg.time_scale
        self._wait_heating = True
        residency_start: float | None = None
        next_report = self._now
        while self._wait_heating:
            self._advance_thermal(self._now)
            if residency_start is None and abs(heater.temp - heater.target) <= TEMP_WINDOW_C:
                residency_start = self._now
            if scale <= 0:
                self._emit(self._temps_line() + " W:0")
                break
            if residency_start is not None and \
                    self._now - residency_start >= RESIDENCY_S * scale:
                break
            if self._now >= next_report:
                if residency_start is None:
                    w = "?"
                else:
                    w = str(int(RESIDENCY_S - (self._now - residency_start) / scale))
                self._emit(self._temps_line() + f" W:{w}")
                next_report = self._now + 1.0 * scale
            yield min(next_report, self._now + 0.25 * scale)
        self._wait_heating = False
        return None

    def _M105(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self._advance_thermal(self._now)
        if self.faults.hit(self.faults.spec.drop_ok, "drop_ok"):
            return "no_ok"
        self.stats.oks += 1
        self._emit("ok" + self._temps_line())
        return "no_ok"
        yield  # pragma: no cover

    def _M155(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.autoreport_s = max(0.0, p.get("S", 1.0))
        self._next_autoreport = (self._now + self._autoreport_period()
                                 if self.autoreport_s > 0 else None)
        return None
        yield  # pragma: no cover

    def _M110(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        if "N" in p:
            self.last_n = int(p["N"])
        return None
        yield  # pragma: no cover

    def _M112(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self._kill(self._now)
        return "no_ok"
        yield  # pragma: no cover

    def _M108(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self._wait_heating = False
        return None
        yield  # pragma: no cover

    def _M410(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self.planner.clear(self._now)
        return None
        yield  # pragma: no cover

    def _M113(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        if "S" in p:
            self.keepalive_s = max(0.0, min(60.0, p["S"]))
        else:
            self._emit(f"echo:M113 S{int(self.keepalive_s)}")
        return None
        yield  # pragma: no cover

    def _M114(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        x, y, z = self.pos
        counts = " ".join(f"{k}:{round(v * s)}" for k, v, s in
                          zip("XYZ", self.pos, STEPS_PER_MM, strict=False))
        self._emit(f"X:{x:.2f} Y:{y:.2f} Z:{z:.2f} E:{self.e:.2f} Count {counts}")
        return None
        yield  # pragma: no cover

    def _M115(self, p: dict[str, float], text: str) -> Generator[float, None, Any]:
        self._emit(
            f"FIRMWARE_NAME:{FIRMWARE} (camber simulator) SOURCE_CODE_URL:"
            "github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:"
            f"{self.cfg.machine_type} KINEMATICS:{self.cfg.kinematics} EXTRUDER_COUNT:1 "
            "UUID:cede2a2f-41a2-4748-9b12-c55c62f367ff")
        caps = {
            "SERIAL_XON_XOFF": 0, "BINARY_FILE_TRANSFER": 0, "EEPROM": 0, "VOLUMETRIC": 1,
            "AUTOREPORT_POS": 0, "AUTOREPORT_TEMP": 1, "PROGRESS": 0, "PRINT_JOB": 1,
            "AUTOLEVEL": 0, "RUNOUT": 0, "Z_PROBE": 0, "LEVELING_DATA": 0, "BUILD_PERCENT": 0,
            "SOFTWARE_POWER": 0, "TOGGLE_LIGHTS": 0, "CASE_LIGHT_BRIGHTNESS": 0,
            "EMERGENCY_PARSER": int(self.cfg.emergency_parser), "HOST_ACTION_COMMANDS": 0,
            "PROMPT_SUPPORT": 0, "SDCARD": 0, "REPEAT": 0, "SD_WRITE": 0,
            "AUTOREPORT_SD_STATUS": 0, "LONG_FILENAME": 0, "THERMAL_PROTECTION": 1,
            "MOTION_MODES": 0, "ARCS": 0, "BABYSTEPPING": 0, "CHAMBER_TEMPERATURE": 0,
            "COOLER_TEMPERATURE": 0, "MEATPACK": 0, "CONFIG_EXPORT": 0,
        }
        for name, value in caps.items():
            self._emit(f"Cap:{name}:{value}")
        return None
        yield  # pragma: no cover
