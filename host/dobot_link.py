"""G-code to the Dobot Magician's stock firmware (binary protocol), sans-I/O.

:func:`translate` turns a G-code file into queued binary commands, lazily: G1 -> SetCPCmd
(velocity from F), G0 -> SetPTPCmd MOVL_XYZ (velocity set by SetPTPCoordinateParams when F
changes), extrusion -> SetEMotor at the speed that feeds the move's E over the move's time,
E-only moves -> SetEMotorS, G4 -> SetWAITCmd, G28 -> SetHOMECmd. Commands it cannot express
raise CamberError with the line number; :func:`check` runs the whole file through it before a
job starts, so a job never fails half way for that. Heater, fan and message commands have no
equivalent on the stock firmware (the printing kit heats on its own controller): they are
skipped and counted.

:class:`DobotMachine` feeds the queue one request at a time: by the free space the arm reports
(GetQueuedCmdLeftSpace, minus what was queued since) and the current index. A queued command
whose reply is lost is never resent blindly: a queued SetWAITCmd(0) marker's index tells whether
it was queued. Alarms (GetAlarmsState) fail the job with their meaning.

Units: mm, mm/min (F), mm/s (Dobot velocities), ms, extruder pulses/s.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from camber.slicer.profile import Profile

from .errors import CamberError
from .jobfile import JobFile
from .protocol import dobot as dp
from .protocol.marlin import command_code, strip_comment

#: Extruder pulses per mm of filament (a 200-step motor, 16 microsteps, MK8-type drive gear).
#: An estimate for the printing kit's extruder: calibrate it on a real arm.
STEPS_PER_MM = 93.0
#: The arm's home pose after SetHOMECmd (mm).
HOME = (200.0, 0.0, 50.0)
MAX_VELOCITY = 320.0  # mm/s
SKIPPED = {"M104", "M109", "M140", "M190", "M106", "M107", "M84", "M18", "M117", "M73", "M105",
           "M400", "G21", "M220", "M221", "M201", "M203", "M204", "M205"}


@dataclass(frozen=True)
class Op:
    """One binary command: the frame, whether it goes into the queue, the job command index it
    comes from, and a short label for messages."""

    frame: bytes
    queued: bool
    job_index: int
    label: str
    target: tuple[float, float, float] | None = None  # where a move ends (mm)
    idempotent: bool = True   # running it twice changes nothing (absolute moves, setters)


def translate(path: Path, profile: Profile, counts: dict[str, int] | None = None
              ) -> Iterator[Op]:
    """The job's G-code as Dobot commands, lazily; CamberError for what cannot be expressed."""
    counts = counts if counts is not None else {}
    absolute, absolute_e = True, True
    x, y, z = HOME
    e = 0.0
    feed = 1200.0
    ptp_speed = -1.0
    emotor = 0
    job = JobFile(path)
    for line in job.commands():
        cmd = line.command
        code = command_code(cmd)
        where = f"line {line.source_line}: {cmd!r}"
        words = _words(cmd, where)
        idx = line.index
        if code in ("G0", "G1"):
            if "F" in words:
                if words["F"] <= 0:
                    raise CamberError(f"{where}: feed rate must be > 0", path)
                feed = words["F"]
            nx, ny, nz = x, y, z
            if absolute:
                nx, ny, nz = words.get("X", x), words.get("Y", y), words.get("Z", z)
            else:
                nx, ny, nz = x + words.get("X", 0.0), y + words.get("Y", 0.0), \
                    z + words.get("Z", 0.0)
            de = 0.0
            if "E" in words:
                de = words["E"] - e if absolute_e else words["E"]
                e = words["E"] if absolute_e else e + words["E"]
            dist = math.dist((x, y, z), (nx, ny, nz))
            v = min(feed / 60.0, MAX_VELOCITY)
            if dist < 1e-9:
                if abs(de) > 1e-9:  # retract / unretract / prime
                    if emotor:
                        emotor = 0
                        yield Op(dp.emotor(0), True, idx, "SetEMotor 0")
                    pps = round(v * STEPS_PER_MM) * (1 if de > 0 else -1)
                    yield Op(dp.emotor_distance(pps, round(abs(de) * STEPS_PER_MM)), True, idx,
                             f"SetEMotorS {de:+.3f} mm", idempotent=False)
                continue
            speed = round(de / (dist / v) * STEPS_PER_MM) if de > 0 else 0
            if speed != emotor:
                emotor = speed
                yield Op(dp.emotor(speed), True, idx, f"SetEMotor {speed}")
            if code == "G0":
                if v != ptp_speed:
                    ptp_speed = v
                    yield Op(dp.ptp_velocity(v, profile.acceleration.travel), True, idx,
                             "SetPTPCoordinateParams")
                yield Op(dp.ptp_move(nx, ny, nz), True, idx, f"SetPTPCmd {nx:.3f} {ny:.3f}",
                         (nx, ny, nz))
            else:
                yield Op(dp.cp_move(nx, ny, nz, v), True, idx, f"SetCPCmd {nx:.3f} {ny:.3f}",
                         (nx, ny, nz))
            x, y, z = nx, ny, nz
        elif code == "G4":
            ms = words.get("P", 0.0) + 1000.0 * words.get("S", 0.0)
            yield Op(dp.wait_ms(round(ms)), True, idx, f"SetWAITCmd {ms:.0f}")
        elif code == "G28":
            if emotor:
                emotor = 0
                yield Op(dp.emotor(0), True, idx, "SetEMotor 0")
            yield Op(dp.home(), True, idx, "SetHOMECmd")
            x, y, z = HOME
        elif code == "G90":
            absolute, absolute_e = True, True
        elif code == "G91":
            absolute, absolute_e = False, False
        elif code == "M82":
            absolute_e = True
        elif code == "M83":
            absolute_e = False
        elif code == "G92":
            if any(k in words for k in "XYZ"):
                raise CamberError(f"{where}: setting X/Y/Z positions (G92) cannot be expressed "
                                  "on the Dobot's stock firmware", path)
            e = words.get("E", 0.0)
        elif code in SKIPPED:
            counts[code] = counts.get(code, 0) + 1
        else:
            raise CamberError(f"{where}: {code} cannot be expressed in the Dobot stock protocol "
                              "(supported: G0 G1 G4 G28 G90 G91 G92 E, M82 M83)", path)
    if emotor:
        yield Op(dp.emotor(0), True, job.info.commands, "SetEMotor 0")


def _words(cmd: str, where: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for w in cmd.split()[1:]:
        if not w[:1].isalpha():
            continue
        try:
            out[w[0].upper()] = float(w[1:]) if len(w) > 1 else 0.0
        except ValueError:
            raise CamberError(f"{where}: cannot read {w!r}") from None
    return out


def check(path: Path, profile: Profile) -> tuple[int, int, dict[str, int]]:
    """Run the whole file through :func:`translate`: (commands in the file, binary commands,
    skipped command counts). Raises CamberError before any job starts."""
    counts: dict[str, int] = {}
    n = sum(1 for _ in translate(path, profile, counts))
    return JobFile(path).info.commands, n, counts


class DobotMachine:
    """The printer-side state machine for the stock firmware (LinkMachine of printer.py)."""

    STATUS_EVERY = 0.25   # s between free-space / index / alarm queries while printing
    REPLY_TIMEOUT = 0.3   # s: the longest wait for a reply (a few round trips when measured)

    def __init__(self, profile: Profile) -> None:
        self.profile = profile
        self.decoder = dp.FrameDecoder()
        self.state = "disconnected"
        self.temps: dict[str, tuple[float, float | None]] = {}
        self.position: list[float] = [*HOME, 0.0]
        self._out: list[bytes] = []
        self._events: list[tuple[str, dict[str, Any]]] = []
        self._pending: tuple[int, bytes, float, Op | None] | None = None  # id, frame, sent, op
        self._setup: list[bytes] = []
        self._ops: Iterator[Op] | None = None
        self._op: Op | None = None
        self._unsure: Op | None = None       # queued op whose reply was lost
        self._markers = 0                    # SetWAITCmd(0) markers sent for it
        self._verify: tuple[Op, int] | None = None  # (op, marker index): check by the pose
        self._last_index = 0
        self._free = 0
        self._current = 0
        self._status_at = -math.inf
        self._status_queue: list[bytes] = []
        self._job: dict[str, Any] | None = None
        self._final: str | None = None
        self._paused = False
        self._now = 0.0
        self.counters: dict[str, int] = {}
        self.rtt = 0.05  # smoothed reply time (s)
        self._space_at = -math.inf

    # -- LinkMachine --------------------------------------------------------------------------

    def connected(self, now: float) -> None:
        self.decoder = dp.FrameDecoder()
        self._pending = None
        self._set_state("connecting")
        self._setup = [dp.clear_alarms(), dp.queue_control(dp.QUEUE_CLEAR),
                       dp.queue_control(dp.QUEUE_START), dp.get_left_space(),
                       dp.get_current_index()]
        self._pump(now)

    def port_lost(self, now: float, reason: str) -> None:
        self._fail(f"serial port lost: {reason}", now, safe=False)
        self._pending = None
        self._set_state("disconnected", reason)

    def receive_bytes(self, data: bytes, now: float) -> None:
        self._now = now
        for f in self.decoder.feed(data):
            self._on_frame(f, now)
        self._pump(now)

    def tick(self, now: float) -> None:
        self._now = now
        p = self._pending
        if p is not None and now - p[2] > min(self.REPLY_TIMEOUT, max(0.02, 5.0 * self.rtt)):
            self._count("lost_replies")
            self._pending = None
            if p[3] is not None:
                self._unsure = p[3]          # never resend a queued command blindly
            elif self.state == "connecting":
                self._setup.insert(0, p[1])  # a setup request: safe to repeat
        self._pump(now)

    def next_deadline(self, now: float) -> float:
        return now + 0.02

    def take_output(self) -> bytes:
        out = b"".join(self._out)
        self._out.clear()
        return out

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        ev, self._events = self._events, []
        return ev

    def prepare_job(self, path: Path) -> tuple[Path, int, int, dict[str, int]]:
        """Translate the whole file once (CamberError for what cannot be expressed)."""
        return (path, *check(path, self.profile))

    def start_job(self, name: str, prepared: Any, now: float) -> None:
        if self.state != "idle":
            raise RuntimeError(f"printer is {self.state}, not idle")
        path, total, n_ops, skipped = prepared
        if skipped:
            self._emit("log", level="warning", text="skipped (no equivalent on the stock "
                       f"firmware): {', '.join(f'{k} x{v}' for k, v in sorted(skipped.items()))}")
        self._ops = translate(path, self.profile)
        self._op = None
        self._final = None
        self.counters = {}
        self._job = {"name": name, "lines_total": total, "ops_total": n_ops, "ops_sent": 0,
                     "lines_sent": 0, "started": now, "first_index": self._last_index + 1,
                     "last_op_index": None}
        self._set_state("printing")
        self._pump(now)

    def pause(self, now: float) -> None:
        if self.state == "printing":
            self._paused = True
            self._out.append(dp.queue_control(dp.QUEUE_STOP))
            self._set_state("paused")

    def resume(self, now: float) -> None:
        if self.state == "paused":
            self._paused = False
            self._out.append(dp.queue_control(dp.QUEUE_START))
            self._set_state("printing")

    def cancel(self, now: float) -> None:
        if self._job is not None and self._final is None:
            self._stop_arm()
            self._close("cancelled", "cancelled by request", now)

    def emergency_stop(self, now: float) -> None:
        self._stop_arm()
        self._fail("emergency stop", now, safe=False)
        self._set_state("error", "emergency stop")

    def console(self, command: str, now: float) -> None:
        self._emit("console", line=f"not sent: the Dobot stock firmware takes no text commands "
                   f"({strip_comment(command)!r})")

    def job_status(self, now: float) -> dict[str, Any]:
        j = self._job
        if j is None:
            return {}
        done = j["lines_sent"]
        total = max(1, j["lines_total"])
        return {"name": j["name"], "lines_sent": done, "lines_total": j["lines_total"],
                "layer": -1, "layer_count": 0, "progress": min(1.0, done / total),
                "elapsed_s": now - j["started"], "remaining_s": None, "filament_mm": 0.0}

    def has_job(self) -> bool:
        return self._job is not None and self._final is None

    # -- internals ----------------------------------------------------------------------------

    def _emit(self, kind: str, **data: Any) -> None:
        self._events.append((kind, data))

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def _set_state(self, state: str, reason: str = "") -> None:
        if state != self.state:
            self.state = state
            self._emit("state", state=state, reason=reason)

    def _send(self, frame: bytes, now: float, op: Op | None = None) -> None:
        self._pending = (frame[3], frame, now, op)
        self._out.append(frame)

    def _stop_arm(self) -> None:
        self._out.append(dp.queue_control(dp.QUEUE_FORCE_STOP))
        self._out.append(dp.emotor(0, queued=False))
        self._ops = None

    def _on_frame(self, f: dp.Frame, now: float) -> None:
        p = self._pending
        if p is None or f.cmd_id != p[0]:
            return  # a late reply to a request given up on, or to a stop command
        self._pending = None
        self.rtt += 0.2 * (min(now - p[2], 1.0) - self.rtt)
        op = p[3]
        if f.cmd_id == dp.QUEUE_LEFT_SPACE and len(f.params) >= 4:
            self._free = int.from_bytes(f.params[:4], "little")
        elif f.cmd_id == dp.QUEUE_CURRENT_INDEX and len(f.params) >= 8:
            self._current = int.from_bytes(f.params[:8], "little")
        elif f.cmd_id == dp.GET_POSE:
            self._on_pose(f.params, now)
        elif f.cmd_id == dp.ALARMS and not f.ctrl & dp.WRITE:
            codes = dp.alarm_bits(f.params)
            if codes:
                self._stop_arm()
                text = "; ".join(dp.alarm_text(c) for c in codes)
                self._fail(f"arm alarm: {text}", now, safe=False)
        elif op is not None or self._unsure is not None:
            index = f.queue_index()
            if index is None:  # queue full: not queued; send it again later
                self._count("queue_full")
                self._free = 0
                self._op = op
                return
            if op is None:  # the reply of a SetWAITCmd(0) marker after a lost reply
                self._resolve_unsure(index, now)
            else:
                self._queued(op, index)
        if self.state == "connecting" and not self._setup and self._pending is None:
            self._set_state("idle")

    def _queued(self, op: Op, index: int) -> None:
        self._last_index = index
        self._free -= 1
        j = self._job
        if j is not None:
            j["ops_sent"] += 1
            j["last_op_index"] = index
            j["lines_sent"] = max(j["lines_sent"], min(op.job_index, j["lines_total"]))

    def _resolve_unsure(self, index: int, now: float) -> None:
        """A marker answered with `index`. The indices between the last known one and it went
        to the lost op and to earlier markers whose replies were lost too."""
        lost, markers = self._unsure, self._markers
        self._unsure, self._markers = None, 0
        gap = index - self._last_index - 1
        base = self._last_index
        self._last_index = index
        self._free -= 1
        if lost is None:
            return
        if gap == markers:            # everything got in, the op first
            self._queued(lost, base + 1)
            self._last_index = index
        elif gap == 0:                # nothing got in: send the op again, after the marker
            self._count("requeued")
            self._op = lost
        elif lost.target is not None:  # ambiguous: let the arm finish, then ask where it is
            self._verify = (lost, index)
        elif lost.idempotent:          # a setter: running it twice changes nothing
            self._count("requeued")
            self._op = lost
        else:
            self._stop_arm()
            self._fail(f"cannot tell whether {lost.label} was queued", now, safe=False)

    def _on_pose(self, params: bytes, now: float) -> None:
        if len(params) < 12 or self._verify is None:
            return
        x, y, z = struct.unpack("<3f", params[:12])
        self.position = [x, y, z, 0.0]
        lost, _ = self._verify
        self._verify = None
        assert lost.target is not None
        if math.dist((x, y, z), lost.target) < 0.01:
            self._queued(lost, self._last_index)   # it ran; the marker came after it
            self._count("verified_by_pose")
        else:
            self._count("requeued")
            self._op = lost

    def _pump(self, now: float) -> None:
        if self._pending is not None:
            return
        if self.state == "connecting":
            if self._setup:
                self._send(self._setup.pop(0), now)
            return
        if self._unsure is not None and self.state in ("printing", "paused"):
            self._count("markers")
            self._markers += 1
            self._send(dp.wait_ms(0), now)
            return
        if self._verify is not None:
            self._send(dp.get_current_index() if self._current < self._verify[1]
                       else dp.get_pose(), now)
            return
        if self._job is None or self._final is not None or self.state not in ("printing",
                                                                               "paused"):
            return
        if not self._status_queue and now - self._status_at > self.STATUS_EVERY:
            self._status_at = now
            self._status_queue = [dp.get_alarms(), dp.get_left_space(), dp.get_current_index()]
        if self._status_queue:
            self._send(self._status_queue.pop(0), now)
            return
        if self._paused:
            return
        if self._op is None and self._ops is not None:
            self._op = next(self._ops, None)
            if self._op is None:
                self._ops = None
        if self._op is not None:
            if self._free >= 2:
                op, self._op = self._op, None
                self._send(op.frame, now, op)
            elif now - self._space_at > 0.02:  # the queue looks full: ask again soon
                self._space_at = now
                self._send(dp.get_left_space(), now)
            return
        last = self._job["last_op_index"]
        if last is None or self._current >= last:
            self._job["lines_sent"] = self._job["lines_total"]
            self._close("done", "", now)

    def _fail(self, reason: str, now: float, safe: bool) -> None:
        if self._job is not None and self._final is None:
            self._close("failed", reason, now)

    def _close(self, final: str, reason: str, now: float) -> None:
        j = self._job
        assert j is not None
        self._final = final
        self._ops = None
        self._op = None
        elapsed = max(now - j["started"], 1e-9)
        stats = {**self.counters, "lines": j["lines_sent"], "lines_total": j["lines_total"],
                 "commands_queued": j["ops_sent"], "resends": 0,
                 "timeouts": self.counters.get("lost_replies", 0),
                 "elapsed_s": round(elapsed, 3), "lines_per_s": round(j["lines_sent"] / elapsed,
                                                                      1)}
        self._emit("job_done", state=final, reason=reason, stats=stats)
        if self.state in ("printing", "paused"):
            self._set_state("idle")
