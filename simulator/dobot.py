"""Dobot Magician stock firmware model, sans-I/O: binary frames in, reply frames out.

Frame: ``AA AA len id ctrl params chk``; len counts id + ctrl + params; ctrl bit 0 = write,
bit 1 = queued; chk = (-(id + ctrl + sum(params))) & 0xFF; little-endian, float32, packed.
Bytes that do not form a valid frame are skipped one at a time until the next ``AA AA``
(resync on garbage); a frame with a bad checksum is ignored (no reply), as on the arm.

Every accepted frame gets one reply with the same id and ctrl. A queued command (ctrl bit 1)
replies at once with its uint64 queue index (1, 2, ...) before it runs; the queue (depth
`queue_depth`, counting the running command) executes in order and in time: PTP moves at the
PTP velocity (SetPTPCoordinateParams x SetPTPCommonParams ratio, mm/s), CP moves at their own
velocity (mm/s), SetWAITCmd for its milliseconds, SetHOMECmd to the home pose; durations are
multiplied by `time_scale`. GetQueuedCmdCurrentIndex is the index of the last finished command
(a command is done when current index >= its index). A target outside the arm's reach raises
the inverse-kinematics alarm (0x11 no solution, 0x12 beyond a joint limit): the move is skipped
and the alarm stays set (GetAlarmsState, 16 bytes of alarm bits) until ClearAllAlarmsState.
A queued command that finds the queue full gets a reply with no index and is not queued.
Motion commands sent without the queued bit are queued all the same (their reply has no index);
SetEMotor without it changes the extruder speed at once.

Log records (executed commands): ``{"i", "cmd", "t", "pos", "e", "index"[, "alarm"]}`` where cmd
is like ``SetPTPCmd mode=2 x=200.000 y=0.000 z=0.000 r=0.000`` and e counts extruder-motor
pulses (SetEMotor speed times the simulated time of the moves it runs over, SetEMotorS
distance). Non-queued setters are logged when they arrive; queries are not logged.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .dobot_kinematics import Joints, forward, inverse
from .faults import Faults, FaultSpec
from .profile import ArmGeometry

# Command ids (Dobot Magician communication protocol).
GET_DEVICE_SN, GET_DEVICE_NAME, GET_DEVICE_VERSION = 0, 1, 2
GET_POSE = 10
ALARMS = 20
HOME_PARAMS, HOME_CMD = 30, 31
PTP_JOINT_PARAMS, PTP_COORD_PARAMS, PTP_JUMP_PARAMS, PTP_COMMON_PARAMS, PTP_CMD = 80, 81, 82, 83, 84
CP_PARAMS, CP_CMD = 90, 91
WAIT_CMD = 110
EMOTOR, EMOTOR_S = 135, 136
QUEUE_START, QUEUE_STOP, QUEUE_FORCE_STOP, QUEUE_CLEAR = 240, 241, 242, 245
QUEUE_CURRENT_INDEX, QUEUE_LEFT_SPACE = 246, 247

NAMES = {
    HOME_PARAMS: "SetHOMEParams", HOME_CMD: "SetHOMECmd", PTP_JOINT_PARAMS: "SetPTPJointParams",
    PTP_COORD_PARAMS: "SetPTPCoordinateParams", PTP_JUMP_PARAMS: "SetPTPJumpParams",
    PTP_COMMON_PARAMS: "SetPTPCommonParams", PTP_CMD: "SetPTPCmd", CP_PARAMS: "SetCPParams",
    CP_CMD: "SetCPCmd", WAIT_CMD: "SetWAITCmd", EMOTOR: "SetEMotor", EMOTOR_S: "SetEMotorS",
}
# Parameter layouts of the setters (struct format after "<").
LAYOUTS = {
    HOME_PARAMS: ("ffff", ("x", "y", "z", "r")),
    HOME_CMD: ("I", ("reserved",)),
    PTP_JOINT_PARAMS: ("8f", ("v1", "v2", "v3", "v4", "a1", "a2", "a3", "a4")),
    PTP_COORD_PARAMS: ("ffff", ("xyz_velocity", "r_velocity", "xyz_acc", "r_acc")),
    PTP_JUMP_PARAMS: ("ff", ("jump_height", "z_limit")),
    PTP_COMMON_PARAMS: ("ff", ("velocity_ratio", "acceleration_ratio")),
    PTP_CMD: ("Bffff", ("mode", "x", "y", "z", "r")),
    CP_PARAMS: ("fffB", ("plan_acc", "junction_vel", "acc", "real_time_track")),
    CP_CMD: ("Bffff", ("mode", "x", "y", "z", "velocity")),
    WAIT_CMD: ("I", ("ms",)),
    EMOTOR: ("BBi", ("index", "enable", "speed")),
    EMOTOR_S: ("BBiI", ("index", "enable", "speed", "distance")),
}
QUEUEABLE = set(LAYOUTS)
MOTION = {HOME_CMD, PTP_CMD, CP_CMD, WAIT_CMD, EMOTOR, EMOTOR_S}
MAX_LEN = 2 + 64  # id + ctrl + the largest parameter block the firmware accepts
ALARM_BYTES = 16
HOME_S = 3.0  # simulated time the homing routine takes on top of the move (s)


def checksum(payload: bytes) -> int:
    """The frame checksum of id + ctrl + params."""
    return (-sum(payload)) & 0xFF


def frame(cmd_id: int, ctrl: int, params: bytes = b"") -> bytes:
    """A complete frame ``AA AA len id ctrl params chk``."""
    payload = bytes([cmd_id, ctrl]) + params
    return b"\xaa\xaa" + bytes([len(payload)]) + payload + bytes([checksum(payload)])


@dataclass
class DobotConfig:
    """Settings: time scale, arm geometry (mm, degrees), queue depth (commands), workspace."""

    time_scale: float = 1.0
    arm: ArmGeometry = field(default_factory=ArmGeometry)
    queue_depth: int = 32
    workspace: tuple[tuple[float, float], ...] = ((120.0, 320.0), (-160.0, 160.0),
                                                  (-60.0, 100.0))
    home: tuple[float, float, float, float] = (200.0, 0.0, 50.0, 0.0)


@dataclass
class _Queued:
    index: int
    cmd_id: int
    values: dict[str, float]


@dataclass
class _Running:
    item: _Queued
    start: float
    end: float
    origin: tuple[float, float, float, float]
    target: tuple[float, float, float, float]
    e_gain: float
    alarm: int = 0


class DobotCore:
    """The Dobot stock firmware state machine (see the module docstring)."""

    def __init__(self, config: DobotConfig, faults: Faults | None = None,
                 log: Callable[[dict[str, Any]], None] | None = None, now: float = 0.0) -> None:
        self.cfg = config
        self.faults = faults or Faults(FaultSpec())
        self._log = log
        self.t0 = now
        self.request: str | None = None
        self.stats: dict[str, int] = {
            "frames": 0, "bad_checksum": 0, "skipped_bytes": 0, "replies": 0,
            "queued": 0, "executed": 0, "queue_overflows": 0, "alarms_raised": 0,
            "unknown_ids": 0, "resets": 0,
        }
        self._started = 0
        self._booted = False
        self._power_on(now)

    def _power_on(self, now: float) -> None:
        self.rx = bytearray()
        if not hasattr(self, "_out"):
            self._out = bytearray()  # replies already sent stay sent across a reset
        self.queue: deque[_Queued] = deque()
        self.running: _Running | None = None
        self.queue_running = True
        self.next_index = 1
        self.current_index = 0
        self.pose = self.cfg.home
        self.alarms: set[int] = set()
        self.params: dict[int, dict[str, float]] = {
            HOME_PARAMS: dict(zip(("x", "y", "z", "r"), self.cfg.home, strict=True)),
            PTP_COORD_PARAMS: {"xyz_velocity": 200.0, "r_velocity": 200.0, "xyz_acc": 200.0,
                               "r_acc": 200.0},
            PTP_JUMP_PARAMS: {"jump_height": 20.0, "z_limit": 100.0},
            PTP_COMMON_PARAMS: {"velocity_ratio": 50.0, "acceleration_ratio": 50.0},
            CP_PARAMS: {"plan_acc": 100.0, "junction_vel": 100.0, "acc": 100.0,
                        "real_time_track": 0},
            PTP_JOINT_PARAMS: dict.fromkeys(("v1", "v2", "v3", "v4", "a1", "a2", "a3", "a4"),
                                            100.0),
        }
        self.emotor_speed = 0.0
        self.e = 0.0

    def boot(self, now: float) -> None:
        """The port was opened: the arm does not reset on open, only its RX buffer is fresh."""
        if self._booted:
            self.rx.clear()
            return
        self._booted = True

    # ------------------------------------------------------------------ I/O
    def receive(self, data: bytes, now: float) -> None:
        """Bytes from the host: parse every complete frame (resync on garbage)."""
        self.step(now)
        self.rx += self.faults.corrupt(data, "in")
        rx = self.rx
        while True:
            start = rx.find(b"\xaa\xaa")
            if start < 0:
                keep = 1 if rx[-1:] == b"\xaa" else 0
                self.stats["skipped_bytes"] += len(rx) - keep
                del rx[:len(rx) - keep]
                return
            if start:
                self.stats["skipped_bytes"] += start
                del rx[:start]
            if len(rx) < 3:
                return
            length = rx[2]
            if length < 2 or length > MAX_LEN:
                self.stats["skipped_bytes"] += 1
                del rx[:1]
                continue
            if len(rx) < 3 + length + 1:
                return
            payload = bytes(rx[3:3 + length])
            if checksum(payload) != rx[3 + length]:
                self.stats["bad_checksum"] += 1
                self.stats["skipped_bytes"] += 1
                del rx[:1]
                continue
            del rx[:3 + length + 1]
            self.stats["frames"] += 1
            self._handle(payload[0], payload[1], payload[2:], now)

    def take_output(self) -> bytes:
        """Reply bytes since the last call (corrupted per the faults)."""
        data = bytes(self._out)
        self._out.clear()
        return self.faults.corrupt(data, "out")

    def next_deadline(self) -> float | None:
        """When the running queued command finishes (None when nothing runs)."""
        return self.running.end if self.running is not None else None

    def _reply(self, cmd_id: int, ctrl: int, params: bytes = b"") -> None:
        if self.faults.hit(self.faults.spec.drop_reply, "drop_reply"):
            return
        if self.faults.hit(self.faults.spec.garbage, "garbage"):
            rng = self.faults.rng
            self._out += bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        self.stats["replies"] += 1
        self._out += frame(cmd_id, ctrl, params)

    # -------------------------------------------------------------- commands
    def _handle(self, cmd_id: int, ctrl: int, params: bytes, now: float) -> None:
        write, queued = bool(ctrl & 1), bool(ctrl & 2)
        if cmd_id == GET_POSE:
            x, y, z, r = self._pose_at(now)
            j, _ = inverse(self.cfg.arm, x, y, z)
            joints = (j.j1, j.j2, j.j3) if j is not None else (0.0, 0.0, 0.0)
            self._reply(cmd_id, ctrl, struct.pack("<8f", x, y, z, r, *joints, r - joints[0]))
        elif cmd_id == ALARMS:
            if write:
                self.alarms.clear()
                self._reply(cmd_id, ctrl)
            else:
                bits = bytearray(ALARM_BYTES)
                for code in self.alarms:
                    bits[code // 8] |= 1 << (code % 8)
                self._reply(cmd_id, ctrl, bytes(bits))
        elif cmd_id == QUEUE_CURRENT_INDEX:
            self._reply(cmd_id, ctrl, struct.pack("<Q", self.current_index))
        elif cmd_id == QUEUE_LEFT_SPACE:
            self._reply(cmd_id, ctrl, struct.pack("<I", self._left_space()))
        elif cmd_id in (QUEUE_START, QUEUE_STOP, QUEUE_FORCE_STOP, QUEUE_CLEAR):
            self._queue_control(cmd_id, now)
            self._reply(cmd_id, ctrl)
        elif cmd_id == GET_DEVICE_VERSION:
            self._reply(cmd_id, ctrl, bytes([3, 7, 0]))
        elif cmd_id in (GET_DEVICE_SN, GET_DEVICE_NAME):
            self._reply(cmd_id, ctrl, b"CAMBERSIM" if cmd_id == GET_DEVICE_SN else b"Dobot")
        elif cmd_id in LAYOUTS:
            fmt, names = LAYOUTS[cmd_id]
            if not write:
                stored = self.params.get(cmd_id)
                if stored is None:
                    self.stats["unknown_ids"] += 1
                    return
                values = [stored[k] for k in names]
                packed = struct.pack("<" + fmt, *[int(v) if c in "BIi" else v for v, c in
                                                  zip(values, _codes(fmt), strict=True)])
                self._reply(cmd_id, ctrl, packed)
                return
            size = struct.calcsize("<" + fmt)
            if len(params) < size:
                return  # a short frame: the arm ignores it
            vals = dict(zip(names, struct.unpack("<" + fmt, params[:size]), strict=True))
            if not queued and cmd_id == EMOTOR:  # an immediate extruder speed change
                self.emotor_speed = float(vals["speed"]) if vals["enable"] else 0.0
                self._record(cmd_id, {k: float(v) for k, v in vals.items()}, now, None)
                self._reply(cmd_id, ctrl)
                return
            if queued or cmd_id in MOTION:
                if self._left_space() <= 0:
                    self.stats["queue_overflows"] += 1
                    self._reply(cmd_id, ctrl)
                    return
                item = _Queued(self.next_index, cmd_id, {k: float(v) for k, v in vals.items()})
                self.next_index += 1
                self.queue.append(item)
                self.stats["queued"] += 1
                self._reply(cmd_id, ctrl, struct.pack("<Q", item.index) if queued else b"")
                self._start_next(now)
            else:
                self.params[cmd_id] = {k: float(v) for k, v in vals.items()}
                self._record(cmd_id, self.params[cmd_id], now, None)
                self._reply(cmd_id, ctrl)
        else:
            self.stats["unknown_ids"] += 1

    def _left_space(self) -> int:
        return max(0, self.cfg.queue_depth - len(self.queue) - (self.running is not None))

    def _queue_control(self, cmd_id: int, now: float) -> None:
        if cmd_id == QUEUE_START:
            self.queue_running = True
            self._start_next(now)
        elif cmd_id == QUEUE_STOP:
            self.queue_running = False  # the running command completes
        elif cmd_id == QUEUE_FORCE_STOP:
            self.queue_running = False
            if self.running is not None:  # stop where the arm is now
                self.pose = self._pose_at(now)
                self.running = None
        elif cmd_id == QUEUE_CLEAR:
            self.queue.clear()

    # ------------------------------------------------------------- execution
    def step(self, now: float) -> None:
        """Finish the running command when its time is up and start the next ones."""
        while self.running is not None and now >= self.running.end:
            self._finish(self.running, now)
            self.running = None
            self._start_next(now)

    def _start_next(self, now: float) -> None:
        while self.running is None and self.queue and self.queue_running:
            item = self.queue.popleft()
            self._started += 1
            spec = self.faults.spec
            if spec.reset_at is not None and self._started == spec.reset_at:
                self.stats["resets"] += 1
                self._power_on(now)
                return
            if spec.disconnect_at is not None and self._started == spec.disconnect_at:
                self.request = "disconnect"
                self.queue.clear()
                return
            run = self._plan(item, now)
            self.running = run
            if now >= run.end:
                self._finish(run, now)
                self.running = None

    def _plan(self, item: _Queued, now: float) -> _Running:
        v = item.values
        origin = self.pose
        target = origin
        duration = 0.0
        e_gain = 0.0
        alarm = 0
        if item.cmd_id in (PTP_CMD, CP_CMD, HOME_CMD):
            if item.cmd_id == HOME_CMD:
                h = self.params[HOME_PARAMS]
                target = (h["x"], h["y"], h["z"], h["r"])
            elif item.cmd_id == PTP_CMD:
                target = self._ptp_target(int(v["mode"]), v, origin)
            else:
                absolute = int(v["mode"]) == 1
                target = ((v["x"], v["y"], v["z"], origin[3]) if absolute else
                          (origin[0] + v["x"], origin[1] + v["y"], origin[2] + v["z"],
                           origin[3]))
            joints, alarm = inverse(self.cfg.arm, *target[:3])
            if joints is None:
                target = origin
            else:
                dist = math.dist(origin[:3], target[:3])
                if item.cmd_id == CP_CMD:
                    speed = v["velocity"] if v["velocity"] > 0 else \
                        self.params[CP_PARAMS]["junction_vel"]
                else:
                    speed = (self.params[PTP_COORD_PARAMS]["xyz_velocity"]
                             * self.params[PTP_COMMON_PARAMS]["velocity_ratio"] / 100.0)
                    if item.cmd_id == PTP_CMD and int(v["mode"]) in (0, 3, 9):
                        dist += 2 * self.params[PTP_JUMP_PARAMS]["jump_height"]
                duration = dist / max(speed, 1e-3)
                if item.cmd_id == HOME_CMD:
                    duration += HOME_S
                e_gain = self.emotor_speed * duration
        elif item.cmd_id == WAIT_CMD:
            duration = v["ms"] / 1000.0
        elif item.cmd_id == EMOTOR:
            self.emotor_speed = v["speed"] if v["enable"] else 0.0
        elif item.cmd_id == EMOTOR_S:
            if v["enable"] and v["speed"]:
                duration = v["distance"] / abs(v["speed"])
                e_gain = math.copysign(v["distance"], v["speed"])
        else:
            self.params[item.cmd_id] = dict(v)
        end = now + duration * self.cfg.time_scale
        return _Running(item, now, end, origin, target, e_gain, alarm)

    def _ptp_target(self, mode: int, v: dict[str, float],
                    origin: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """Target pose of a PTP command: modes 0-2, 9 absolute xyz, 3-5 joint angles,
        6 joint increments, 7-8 xyz increments."""
        if mode in (0, 1, 2, 9):
            return v["x"], v["y"], v["z"], v["r"]
        if mode in (7, 8):
            return origin[0] + v["x"], origin[1] + v["y"], origin[2] + v["z"], origin[3] + v["r"]
        if mode in (3, 4, 5, 6):
            j = Joints(v["x"], v["y"], v["z"])
            if mode == 6:
                cur, _ = inverse(self.cfg.arm, *origin[:3])
                base = cur or Joints(0.0, 0.0, 0.0)
                j = Joints(base.j1 + v["x"], base.j2 + v["y"], base.j3 + v["z"])
            x, y, z = forward(self.cfg.arm, j)
            return x, y, z, v["r"] + j.j1
        return origin

    def _finish(self, run: _Running, now: float) -> None:
        item = run.item
        if run.alarm:
            self.alarms.add(run.alarm)
            self.stats["alarms_raised"] += 1
        self.pose = run.target
        self.e += run.e_gain
        self.current_index = item.index
        self.stats["executed"] += 1
        self._record(item.cmd_id, item.values, now, item.index, run.alarm)

    def _pose_at(self, now: float) -> tuple[float, float, float, float]:
        run = self.running
        if run is None or run.end <= run.start:
            return self.pose
        frac = min(1.0, max(0.0, (now - run.start) / (run.end - run.start)))
        return tuple(a + (b - a) * frac for a, b in  # type: ignore[return-value]
                     zip(run.origin, run.target, strict=True))

    def _record(self, cmd_id: int, values: dict[str, float], now: float,
                index: int | None, alarm: int = 0) -> None:
        if self._log is None:
            return
        parts = [NAMES[cmd_id]]
        for key, value in values.items():
            if key == "reserved":
                continue
            parts.append(f"{key}={int(value)}" if key in _INT_KEYS else f"{key}={value:.3f}")
        rec: dict[str, Any] = {"cmd": " ".join(parts), "t": round(now - self.t0, 4),
                               "pos": [round(c, 4) for c in self.pose[:3]],
                               "e": round(self.e, 3), "index": index}
        if alarm:
            rec["alarm"] = alarm
        self._log(rec)

    def summary(self) -> dict[str, Any]:
        """Counters for the summary record."""
        return {**self.stats, "faults": dict(self.faults.counts),
                "current_index": self.current_index, "queue_left": self._left_space(),
                "alarms": sorted(self.alarms), "pos": [round(c, 4) for c in self.pose[:3]],
                "e": round(self.e, 3), "commands": self.stats["executed"]}


_INT_KEYS = {"mode", "index", "enable", "speed", "distance", "ms", "real_time_track"}


def _codes(fmt: str) -> list[str]:
    """Expand a struct format like "8f" or "Bffff" into one code per value."""
    out: list[str] = []
    count = ""
    for ch in fmt:
        if ch.isdigit():
            count += ch
        else:
            out.extend(ch * int(count or "1"))
            count = ""
    return out
