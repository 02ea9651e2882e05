"""The Dobot Magician stock-firmware protocol, sans-I/O: frames encoded and decoded.

Frame: `AA AA len id ctrl params chk`; `len` counts id + ctrl + params; ctrl bit 0 = write,
bit 1 = queued; chk = (-(id + ctrl + sum(params))) & 0xFF. Little-endian, float32, packed.
A queued command's reply carries its uint64 queue index. :class:`FrameDecoder` finds frames in
a byte stream and skips garbage (a bad checksum drops one byte and searches again).

Units: mm, mm/s, ms (SetWAITCmd), extruder-motor pulses/s (SetEMotor).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

GET_POSE = 10
ALARMS = 20
HOME_CMD = 31
PTP_COORD_PARAMS, PTP_COMMON_PARAMS, PTP_CMD = 81, 83, 84
CP_PARAMS, CP_CMD = 90, 91
WAIT_CMD = 110
EMOTOR, EMOTOR_S = 135, 136
QUEUE_START, QUEUE_STOP, QUEUE_FORCE_STOP, QUEUE_CLEAR = 240, 241, 242, 245
QUEUE_CURRENT_INDEX, QUEUE_LEFT_SPACE = 246, 247

WRITE, QUEUED = 0x01, 0x02
PTP_MOVL_XYZ = 2
CP_ABSOLUTE = 1

#: Alarm bit -> meaning (Dobot Magician alarm codes; the ones a print can raise).
ALARM_MEANINGS = {
    0x00: "reset occurred", 0x01: "undefined instruction", 0x02: "file system error",
    0x03: "communication error between MCU and FPGA", 0x04: "angle sensor reading error",
    0x10: "plan: inverse kinematics singularity", 0x11: "plan: target out of reach (no inverse "
    "kinematics solution)", 0x12: "plan: target beyond a joint limit", 0x13: "plan: repeated "
    "input", 0x15: "plan: arc input parameter error", 0x16: "plan: jump parameter error",
    0x20: "move: inverse kinematics singularity", 0x21: "move: target out of reach",
    0x22: "move: beyond a joint limit", 0x30: "over speed", 0x40: "limit switch: J1 positive",
    0x41: "limit switch: J1 negative", 0x42: "limit switch: J2 positive",
    0x43: "limit switch: J2 negative", 0x44: "limit switch: J3 positive",
    0x45: "limit switch: J3 negative", 0x50: "motor lost step", 0x51: "motor over temperature",
}


def checksum(payload: bytes) -> int:
    """The checksum of id + ctrl + params."""
    return (-sum(payload)) & 0xFF


def encode(cmd_id: int, ctrl: int, params: bytes = b"") -> bytes:
    """A whole frame."""
    payload = bytes([cmd_id & 0xFF, ctrl & 0xFF]) + params
    if len(payload) > 255:
        raise ValueError("frame too long")
    return b"\xaa\xaa" + bytes([len(payload)]) + payload + bytes([checksum(payload)])


@dataclass(frozen=True)
class Frame:
    """A decoded frame: command id, ctrl byte, parameter bytes."""

    cmd_id: int
    ctrl: int
    params: bytes

    @property
    def queued(self) -> bool:
        """ctrl bit 1."""
        return bool(self.ctrl & QUEUED)

    def queue_index(self) -> int | None:
        """The uint64 queue index of a queued command's reply (None if it has none)."""
        return struct.unpack("<Q", self.params[:8])[0] if len(self.params) >= 8 else None


class FrameDecoder:
    """Bytes in, frames out; garbage is skipped (resync on the next `AA AA`)."""

    def __init__(self, max_len: int = 80) -> None:
        self._buf = bytearray()
        self._max = max_len
        self.skipped = 0

    def feed(self, data: bytes) -> list[Frame]:
        """Add bytes; return the frames completed."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        while True:
            start = buf.find(b"\xaa\xaa")
            if start < 0:
                keep = 1 if buf[-1:] == b"\xaa" else 0
                self.skipped += len(buf) - keep
                del buf[:len(buf) - keep]
                return out
            if start:
                self.skipped += start
                del buf[:start]
            if len(buf) < 3:
                return out
            length = buf[2]
            if length < 2 or length > self._max:
                self.skipped += 1
                del buf[:1]
                continue
            if len(buf) < 3 + length + 1:
                return out
            payload = bytes(buf[3:3 + length])
            if checksum(payload) != buf[3 + length]:
                self.skipped += 1
                del buf[:1]
                continue
            del buf[:3 + length + 1]
            out.append(Frame(payload[0], payload[1], payload[2:]))


# --- commands ------------------------------------------------------------------------------


def get_pose() -> bytes:
    """GetPose (reply: x, y, z, r, j1..j4 as 8 float32)."""
    return encode(GET_POSE, 0)


def get_alarms() -> bytes:
    """GetAlarmsState (reply: 16 bytes of alarm bits)."""
    return encode(ALARMS, 0)


def clear_alarms() -> bytes:
    """ClearAllAlarmsState."""
    return encode(ALARMS, WRITE)


def home() -> bytes:
    """SetHOMECmd, queued."""
    return encode(HOME_CMD, WRITE | QUEUED, struct.pack("<I", 0))


def ptp_move(x: float, y: float, z: float, r: float = 0.0) -> bytes:
    """SetPTPCmd MOVL_XYZ (a straight line) to x, y, z (mm), queued."""
    return encode(PTP_CMD, WRITE | QUEUED, struct.pack("<Bffff", PTP_MOVL_XYZ, x, y, z, r))


def ptp_velocity(xyz_mm_s: float, acc_mm_s2: float) -> bytes:
    """SetPTPCoordinateParams: Cartesian velocity and acceleration of PTP moves, queued."""
    return encode(PTP_COORD_PARAMS, WRITE | QUEUED,
                  struct.pack("<ffff", xyz_mm_s, xyz_mm_s, acc_mm_s2, acc_mm_s2))


def cp_move(x: float, y: float, z: float, velocity_mm_s: float) -> bytes:
    """SetCPCmd absolute to x, y, z (mm) at velocity (mm/s), queued."""
    return encode(CP_CMD, WRITE | QUEUED, struct.pack("<Bffff", CP_ABSOLUTE, x, y, z,
                                                      velocity_mm_s))


def wait_ms(ms: int) -> bytes:
    """SetWAITCmd (ms), queued."""
    return encode(WAIT_CMD, WRITE | QUEUED, struct.pack("<I", max(0, int(ms))))


def emotor(speed_pps: int, index: int = 0, queued: bool = True) -> bytes:
    """SetEMotor: extruder stepper at `speed_pps` pulses/s (0 = off)."""
    return encode(EMOTOR, WRITE | (QUEUED if queued else 0),
                  struct.pack("<BBi", index, 1 if speed_pps else 0, int(speed_pps)))


def emotor_distance(speed_pps: int, pulses: int, index: int = 0) -> bytes:
    """SetEMotorS: move the extruder `pulses` at `speed_pps` (sign = direction), queued."""
    return encode(EMOTOR_S, WRITE | QUEUED,
                  struct.pack("<BBiI", index, 1, int(speed_pps), abs(int(pulses))))


def queue_control(cmd_id: int) -> bytes:
    """Queue start (240), stop (241), force stop (242) or clear (245)."""
    if cmd_id not in (QUEUE_START, QUEUE_STOP, QUEUE_FORCE_STOP, QUEUE_CLEAR):
        raise ValueError(f"not a queue control id: {cmd_id}")
    return encode(cmd_id, WRITE)


def get_current_index() -> bytes:
    """GetQueuedCmdCurrentIndex (reply uint64: the last finished command's index)."""
    return encode(QUEUE_CURRENT_INDEX, 0)


def get_left_space() -> bytes:
    """GetQueuedCmdLeftSpace (reply uint32: free queue slots)."""
    return encode(QUEUE_LEFT_SPACE, 0)


def alarm_bits(params: bytes) -> list[int]:
    """The alarm codes set in a GetAlarmsState reply."""
    return [i * 8 + b for i, byte in enumerate(params) for b in range(8) if byte >> b & 1]


def alarm_text(code: int) -> str:
    """What an alarm code means."""
    return ALARM_MEANINGS.get(code, f"alarm 0x{code:02X}")
