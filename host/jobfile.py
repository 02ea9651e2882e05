"""A G-code job read lazily from its file, with progress and time left.

:func:`scan` reads the file once (constant memory) for what progress needs: the number of
commands, the layer count, the header's time estimate, and lines that cannot be sent (too long
for the firmware's line buffer). :meth:`JobFile.commands` then yields the commands one by one,
comments stripped, with the layer each belongs to. :class:`Progress` turns "commands done" and
the elapsed time into a fraction and a time left.

Recognised header and layer comments (camber's writer, Cura, PrusaSlicer):
`;ESTIMATED_TIME_S:<s>`, `;TIME:<s>` (Cura), `; estimated printing time (normal mode) = 1h 2m 3s`
(PrusaSlicer); `;LAYER_COUNT:<n>`; `;LAYER:<k>` (0-based) or `;LAYER_CHANGE`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .errors import CamberError
from .protocol.marlin import MAX_CMD_SIZE, strip_comment

# Room kept for `N<number> ` and `*<cs>` around a command: numbers up to 9,999,999.
_NUMBER_ROOM = len("N9999999 ") + len("*255")

_TIME_RES = (
    re.compile(r"^;\s*ESTIMATED_TIME(?:_S)?\s*[:=]\s*([\d.]+)", re.IGNORECASE),
    re.compile(r"^;\s*TIME\s*:\s*([\d.]+)"),
    re.compile(r"^;\s*PRINT\.ESTIMATED_TIME\s*[:=]\s*([\d.]+)", re.IGNORECASE),
)
_PRUSA_TIME_RE = re.compile(r"^;\s*estimated printing time(?: \(normal mode\))?\s*=\s*(.+)$",
                            re.IGNORECASE)
_DURATION_RE = re.compile(r"(\d+)\s*([dhms])")
_LAYER_RE = re.compile(r"^;\s*LAYER\s*:\s*(-?\d+)", re.IGNORECASE)
_LAYER_COUNT_RE = re.compile(r"^;\s*LAYER_COUNT\s*:\s*(\d+)", re.IGNORECASE)


def _duration(text: str) -> float | None:
    parts = _DURATION_RE.findall(text)
    if not parts:
        return None
    scale = {"d": 86400, "h": 3600, "m": 60, "s": 1}
    return float(sum(int(v) * scale[u] for v, u in parts))


@dataclass(frozen=True)
class JobLine:
    """One command to send: `index` counts commands from 0, `source_line` is the 1-based line in
    the file, `layer` the current `;LAYER:` (-1 before the first)."""

    index: int
    source_line: int
    command: str
    layer: int


@dataclass(frozen=True)
class JobInfo:
    """What one pass over the file found.

    commands: lines with a command after comments are stripped; layer_count: from
    `;LAYER_COUNT:` or the layer marks; estimated_s: the header's estimate in seconds (None if the
    file has none); size_bytes: file size.
    """

    commands: int
    layer_count: int
    estimated_s: float | None
    size_bytes: int


def scan(path: Path, max_cmd_size: int = MAX_CMD_SIZE) -> JobInfo:
    """Read the whole file once; raise CamberError for a missing, unreadable or unsendable file."""
    if not path.is_file():
        raise CamberError("no such file", path)
    limit = max_cmd_size - 1 - _NUMBER_ROOM
    commands = 0
    layers = 0
    declared_layers: int | None = None
    estimate: float | None = None
    try:
        with path.open("r", encoding="utf-8", errors="replace", newline=None) as fh:
            for lineno, raw in enumerate(fh, 1):
                if raw.startswith(";"):
                    if estimate is None and lineno < 2000:
                        estimate = _header_time(raw)
                    m = _LAYER_RE.match(raw)
                    if m:
                        layers = max(layers, int(m.group(1)) + 1)
                    elif raw.startswith(";LAYER_CHANGE"):
                        layers += 1
                    mc = _LAYER_COUNT_RE.match(raw)
                    if mc:
                        declared_layers = int(mc.group(1))
                    continue
                cmd = strip_comment(raw)
                if not cmd:
                    continue
                if len(cmd) > limit:
                    raise CamberError(
                        f"line {lineno}: command of {len(cmd)} characters is longer than the "
                        f"firmware's line buffer allows ({limit} with number and checksum)", path)
                if "*" in cmd:
                    raise CamberError(f"line {lineno}: '*' inside a command (it would be read as "
                                      "a checksum)", path)
                commands += 1
    except OSError as err:
        raise CamberError(f"cannot read: {err.__class__.__name__}", path) from None
    return JobInfo(commands, declared_layers if declared_layers is not None else layers,
                   estimate, path.stat().st_size)


def _header_time(line: str) -> float | None:
    for rx in _TIME_RES:
        m = rx.match(line)
        if m:
            try:
                return float(m.group(1))
            except ValueError:
                return None
    m2 = _PRUSA_TIME_RE.match(line)
    return _duration(m2.group(1)) if m2 else None


class JobFile:
    """A G-code file to stream; `info` from one scan, commands read lazily."""

    def __init__(self, path: str | Path, max_cmd_size: int = MAX_CMD_SIZE) -> None:
        self.path = Path(path)
        self.info = scan(self.path, max_cmd_size)

    def commands(self, start: int = 0) -> Iterator[JobLine]:
        """Yield the commands from command index `start` on (comments stripped)."""
        index = 0
        layer = -1
        with self.path.open("r", encoding="utf-8", errors="replace", newline=None) as fh:
            for lineno, raw in enumerate(fh, 1):
                if raw.startswith(";"):
                    m = _LAYER_RE.match(raw)
                    if m:
                        layer = int(m.group(1))
                    elif raw.startswith(";LAYER_CHANGE"):
                        layer += 1
                    continue
                cmd = strip_comment(raw)
                if not cmd:
                    continue
                if index >= start:
                    yield JobLine(index, lineno, cmd, layer)
                index += 1


class Progress:
    """Fraction done and time left for a job of `total` commands.

    The header's estimate (seconds) is corrected by the pace so far: after a fraction f done in
    t seconds the remaining time is a blend of estimate * (1 - f) and t * (1 - f) / f that trusts
    the measured pace more as f grows. Without an estimate only the pace is used.
    """

    def __init__(self, total: int, estimated_s: float | None) -> None:
        self.total = max(total, 0)
        self.estimated_s = estimated_s

    def fraction(self, done: int) -> float:
        """Commands done / total, in 0..1 (1 for an empty job)."""
        return 1.0 if self.total == 0 else min(1.0, max(0.0, done / self.total))

    def remaining_s(self, done: int, elapsed_s: float) -> float | None:
        """Seconds left, or None when there is nothing to go on yet."""
        f = self.fraction(done)
        if f >= 1.0:
            return 0.0
        by_estimate = self.estimated_s * (1.0 - f) if self.estimated_s is not None else None
        by_pace = elapsed_s * (1.0 - f) / f if f > 0 and elapsed_s > 0 else None
        if by_estimate is None:
            return by_pace
        if by_pace is None:
            return by_estimate
        w = min(1.0, f * 2.0)  # trust the pace fully from half way
        return (1.0 - w) * by_estimate + w * by_pace
