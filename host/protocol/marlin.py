"""The Marlin serial protocol, sans-I/O: lines the firmware sends in, typed events out; G-code
lines in, numbered and checksummed bytes out.

Covers Marlin 2.1 and the dialects of the hosts' usual counterparts: `ok` with optional fields
(`ok N12 P15 B3` of ADVANCED_OK, Repetier's `ok 12`, `ok T:...` of M105), `Resend: N` /
`Resend:N` / `rs N12` / `rs 12`, Repetier's `wait`, `echo:busy: processing`, `start`, the three
line errors, fatal errors (`Error:Printer halted. kill() called!`, `!!`), temperature reports
(M105, M155 auto-report, M109/M190 waits), M114 positions, M115 firmware name and `Cap:` lines.

Nothing here reads a clock or a port: :func:`parse_line` takes one decoded line,
:class:`LineSplitter` turns received bytes into lines, :func:`encode_numbered` makes the bytes to
send.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

#: Marlin's MAX_CMD_SIZE: a received line (N, command and checksum) holds at most 95 characters.
MAX_CMD_SIZE = 96


# ---------------------------------------------------------------------------------------------
# Events (one per received line)


@dataclass(frozen=True)
class Ok:
    """`ok`, with the fields some firmwares add.

    n: the line number acknowledged (ADVANCED_OK `N`, Repetier `ok 12`), else None.
    planner: free planner blocks (`P`), buffer: free command-buffer slots (`B`), else None.
    temps: the temperatures when the ok carries a report (`ok T:21.0 /0.0 ...`, M105's answer).
    """

    n: int | None = None
    planner: int | None = None
    buffer: int | None = None
    temps: dict[str, tuple[float, float | None]] | None = None


@dataclass(frozen=True)
class Resend:
    """The firmware asks for everything from line `n` again."""

    n: int


@dataclass(frozen=True)
class LineError:
    """One of Marlin's line errors; `kind` is "checksum", "line_number", "no_checksum" or
    "no_line_number". `last_line` is the last line number the firmware accepted."""

    kind: str
    last_line: int | None
    text: str


@dataclass(frozen=True)
class Busy:
    """Host keepalive (`echo:busy: processing`, `busy: paused for user`...)."""

    reason: str


@dataclass(frozen=True)
class Wait:
    """Repetier's idle `wait` (the firmware has an empty buffer)."""


@dataclass(frozen=True)
class Start:
    """The boot banner's `start`: the board (re)started; whatever was queued is lost."""


@dataclass(frozen=True)
class Fatal:
    """The firmware halted (kill(), `!!`, stopped due to errors): it accepts nothing more."""

    text: str


@dataclass(frozen=True)
class ErrorMessage:
    """A non-fatal `Error:` line (e.g. a heater message before the halt, or an unknown one)."""

    text: str


@dataclass(frozen=True)
class UnknownCommand:
    """`echo:Unknown command: "X"` (Marlin answers it with ok as well)."""

    command: str


@dataclass(frozen=True)
class Temperature:
    """A temperature report without ok (M155 auto-report, M109/M190 waiting).

    temps: name -> (actual, target or None) in degrees Celsius; names are "hotend", "bed",
    "hotend1"..., "chamber".
    """

    temps: dict[str, tuple[float, float | None]]


@dataclass(frozen=True)
class Position:
    """M114's report: x, y, z in mm, e in mm of filament."""

    x: float
    y: float
    z: float
    e: float


@dataclass(frozen=True)
class FirmwareInfo:
    """M115's first line: FIRMWARE_NAME and the other KEY:value fields."""

    name: str
    fields: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Capability:
    """One M115 `Cap:NAME:0/1` line."""

    name: str
    enabled: bool


@dataclass(frozen=True)
class Echo:
    """Any other `echo:` or `//` line (text without the prefix)."""

    text: str


@dataclass(frozen=True)
class Message:
    """A line that matches nothing above (kept for the log and the console)."""

    text: str


Event = (Ok | Resend | LineError | Busy | Wait | Start | Fatal | ErrorMessage | UnknownCommand
         | Temperature | Position | FirmwareInfo | Capability | Echo | Message)


# ---------------------------------------------------------------------------------------------
# Parsing

_NUM = r"-?\d+(?:\.\d*)?"
_TEMP_RE = re.compile(rf"(?<![A-Za-z@])([TBC]\d?):\s*({_NUM})(?:\s*/\s*({_NUM}))?")
_OK_FIELD_RE = re.compile(r"\b([NPB])(\d+)\b")
_RESEND_RE = re.compile(r"^(?:resend|rs)\b\s*:?\s*N?:?\s*(\d+)\s*$", re.IGNORECASE)
_LAST_LINE_RE = re.compile(r"Last Line:\s*(-?\d+)\s*$", re.IGNORECASE)
_POS_RE = re.compile(rf"\b([XYZE]):\s*({_NUM})")
_FATAL_MARKS = ("printer halted", "kill() called", "stopped due to errors", "printer stopped")
_LINE_ERRORS = (
    ("checksum mismatch", "checksum"),
    ("line number is not last line number", "line_number"),
    ("no checksum with line number", "no_checksum"),
    ("no line number with checksum", "no_line_number"),
)


def _temp_name(code: str) -> str:
    letter, index = code[0], code[1:]
    base = {"T": "hotend", "B": "bed", "C": "chamber"}[letter]
    return base + index if index and index != "0" else base


def parse_temps(text: str) -> dict[str, tuple[float, float | None]]:
    """Temperatures in a report such as `T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0` (degrees C).

    With several hotends Marlin prints `T:` (the active one) and `T0:`, `T1:`...; `T0` is
    folded into "hotend" (the same heater as `T`).
    """
    temps: dict[str, tuple[float, float | None]] = {}
    for code, actual, target in _TEMP_RE.findall(text):
        name = _temp_name(code)
        if name in temps and code != "T" and code != "B":
            continue
        temps[name] = (float(actual), float(target) if target else None)
    return temps


def _parse_ok(rest: str) -> Ok:
    temps = parse_temps(rest) if "T:" in rest or "B:" in rest else None
    head = rest.split("T:", 1)[0] if temps else rest
    fields = {k: int(v) for k, v in _OK_FIELD_RE.findall(head)}
    n = fields.get("N")
    if n is None:
        bare = head.strip().split(" ", 1)[0]
        if bare.isdigit():  # Repetier: `ok 123`
            n = int(bare)
    return Ok(n=n, planner=fields.get("P"), buffer=fields.get("B"), temps=temps or None)


def parse_line(line: str) -> Event | None:
    """Parse one line from the firmware (without or with its line ending); None if empty."""
    text = line.strip().strip("\x00")
    if not text:
        return None
    low = text.lower()
    if low.startswith("ok") and (len(low) == 2 or not low[2].isalnum()):
        return _parse_ok(text[3:])
    if low.startswith(("resend", "rs ", "rs:")):
        m = _RESEND_RE.match(text)
        if m:
            return Resend(int(m.group(1)))
        return Message(text)
    if low == "start":
        return Start()
    if low == "wait":
        return Wait()
    if low.startswith("!!"):
        return Fatal(text[2:].strip() or text)
    body = text[5:].strip() if low.startswith("echo:") else None
    if low.startswith("error:") or low.startswith("error "):
        msg = text[6:].strip()
        lmsg = msg.lower()
        for mark, kind in _LINE_ERRORS:
            if lmsg.startswith(mark):
                m = _LAST_LINE_RE.search(msg)
                return LineError(kind, int(m.group(1)) if m else None, msg)
        if any(mark in lmsg for mark in _FATAL_MARKS):
            return Fatal(msg)
        return ErrorMessage(msg)
    if body is not None or low.startswith("busy:"):
        inner = body if body is not None else text
        linner = inner.lower()
        if linner.startswith("busy:"):
            return Busy(inner[5:].strip())
        if linner.startswith("unknown command:"):
            return UnknownCommand(inner[16:].strip().strip('"'))
        return Echo(inner)
    if low.startswith("firmware_name:"):
        return _parse_firmware(text)
    if low.startswith("cap:"):
        parts = text[4:].rsplit(":", 1)
        if len(parts) == 2 and parts[1].strip() in ("0", "1"):
            return Capability(parts[0].strip().upper(), parts[1].strip() == "1")
        return Message(text)
    if text.startswith("//"):
        return Echo(text[2:].strip())
    if "T:" in text or text.startswith("B:"):
        temps = parse_temps(text)
        if temps:
            return Temperature(temps)
    if text.startswith("X:"):
        pos = dict(_POS_RE.findall(text.split("Count", 1)[0]))
        if all(k in pos for k in "XYZ"):
            return Position(float(pos["X"]), float(pos["Y"]), float(pos["Z"]),
                            float(pos.get("E", 0.0)))
    return Message(text)


_FW_KEY_RE = re.compile(r"\b([A-Z_]{3,}):")


def _parse_firmware(text: str) -> FirmwareInfo:
    keys = list(_FW_KEY_RE.finditer(text))
    fields: dict[str, str] = {}
    for i, m in enumerate(keys):
        end = keys[i + 1].start() if i + 1 < len(keys) else len(text)
        fields[m.group(1)] = text[m.end():end].strip()
    return FirmwareInfo(fields.get("FIRMWARE_NAME", ""), fields)


class LineSplitter:
    """Bytes as they arrive -> complete lines (decoded, line ending removed).

    A line ends at `\\n`; a `\\r` before it is removed. Undecodable bytes become U+FFFD. A
    line longer than `max_line` bytes without an ending is cut there (a firmware gone mad cannot
    make the host hold unbounded memory).
    """

    def __init__(self, max_line: int = 4096) -> None:
        self._buf = b""
        self._max = max_line

    def feed(self, data: bytes) -> list[str]:
        """Add received bytes; return the lines they complete (empty lines included)."""
        buf = self._buf + data
        parts = buf.split(b"\n")
        rest = parts.pop()
        while len(rest) > self._max:
            parts.append(rest[: self._max])
            rest = rest[self._max:]
        self._buf = rest
        return [p.rstrip(b"\r").decode("utf-8", "replace") for p in parts]


# ---------------------------------------------------------------------------------------------
# Encoding


def strip_comment(line: str) -> str:
    """The command part of a G-code line: `;` comments and surrounding whitespace removed.

    Marlin drops everything after `;` (the checksum too), so comments must go before numbering.
    """
    cut = line.find(";")
    if cut >= 0:
        line = line[:cut]
    return line.strip()


def checksum(data: bytes) -> int:
    """XOR of all bytes (Marlin's line checksum, 0..255)."""
    cs = 0
    for b in data:
        cs ^= b
    return cs


def _ascii(command: str) -> bytes:
    return command.encode("ascii", "replace")


def encode_numbered(n: int, command: str) -> bytes:
    """`N<n> <command>*<checksum>\\n` as bytes; `command` must have no comment or line ending.

    Non-ASCII characters become `?` (Marlin reads bytes; the checksum covers what is sent).
    """
    body = b"N%d %s" % (n, _ascii(command))
    return body + b"*%d\n" % checksum(body)


def encode_unnumbered(command: str) -> bytes:
    """`<command>\\n` as bytes, for commands sent without a number (M105 probes, M112)."""
    return _ascii(command) + b"\n"


def numbered_length(n: int, command: str) -> int:
    """Length in characters of `N<n> <command>*<cs>` without the line ending."""
    return len(encode_numbered(n, command)) - 1


def fits(n: int, command: str, max_cmd_size: int = MAX_CMD_SIZE) -> bool:
    """Whether the numbered line fits Marlin's MAX_CMD_SIZE (at most max_cmd_size - 1 chars)."""
    return numbered_length(n, command) <= max_cmd_size - 1


def decode_numbered(line: bytes) -> tuple[int, str] | None:
    """The inverse of :func:`encode_numbered`: (n, command) if the number and checksum are valid,
    else None. (What the firmware does; used by tests and tools.)"""
    raw = line.rstrip(b"\r\n")
    star = raw.rfind(b"*")
    if not raw.startswith(b"N") or star < 0:
        return None
    body, cs_text = raw[:star], raw[star + 1:]
    if not cs_text.isdigit() or int(cs_text) != checksum(body):
        return None
    space = body.find(b" ")
    head = body[1:space] if space >= 0 else body[1:]
    if not head.lstrip(b"-").isdigit():
        return None
    command = body[space + 1:].decode("ascii", "replace") if space >= 0 else ""
    return int(head), command


#: Commands that may take long before their ok (homing, probing, heating waits, dwell, drain).
LONG_COMMANDS = frozenset({"G28", "G29", "G30", "G33", "G34", "G4", "M109", "M190", "M191",
                           "M303", "M400", "M600", "M0", "M1", "G76", "M48"})


def command_code(command: str) -> str:
    """The command word of a G-code command, upper case: `g1 x1` -> `G1`, `G01` -> `G1`."""
    word = command.split(None, 1)[0].upper() if command.strip() else ""
    if len(word) > 1 and word[0] in "GMT" and word[1:].isdigit():
        return word[0] + str(int(word[1:]))
    return word
