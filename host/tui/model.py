"""Read the daemon's status answers into small typed views, defensively.

These are views of the last answer, not printer state: the daemon owns that. Every field may be
missing or of the wrong type in an answer from another version; each then reads as "unknown".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


def _num(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int | float):
        return float(v)
    try:
        return float(v) if isinstance(v, str) and v.strip() else None
    except ValueError:
        return None


def _int(v: Any) -> int | None:
    n = _num(v)
    return None if n is None else int(n)


def _layer(v: Any) -> int | None:
    """A 0-based layer number; negative (before the first layer mark) reads as None."""
    n = _int(v)
    return None if n is None or n < 0 else n


def _dict(v: Any) -> dict[str, Any]:
    return v if isinstance(v, dict) else {}


def _str(v: Any) -> str | None:
    return None if v is None else str(v)


@dataclass(frozen=True)
class Heater:
    """One heater's reading: actual and target in degrees C (None when unknown)."""

    actual: float | None = None
    target: float | None = None

    @classmethod
    def read(cls, data: Any) -> Heater:
        """From `{"actual": .., "target": ..}`."""
        d = _dict(data)
        return cls(_num(d.get("actual")), _num(d.get("target")))


@dataclass(frozen=True)
class JobView:
    """The current job as the dashboard shows it."""

    id: Any = None
    name: str = "?"
    state: str | None = None
    layer: int | None = None
    layer_count: int | None = None
    progress: float | None = None
    elapsed_s: float | None = None
    remaining_s: float | None = None
    filament_mm: float | None = None
    reason: str | None = None


@dataclass(frozen=True)
class QueueRow:
    """One job in the queue table."""

    id: Any
    name: str
    state: str
    reason: str = ""


@dataclass(frozen=True)
class StatusView:
    """One `GET /api/status` answer, read."""

    printer_state: str = "unknown"
    printer_connected: bool = False
    port: str | None = None
    hotend: Heater = field(default_factory=Heater)
    bed: Heater = field(default_factory=Heater)
    job: JobView | None = None
    queue: tuple[QueueRow, ...] = ()
    version: str | None = None
    inbox: str | None = None

    @classmethod
    def read(cls, data: Any) -> StatusView:
        """Read a status answer; anything missing becomes unknown."""
        d = _dict(data)
        printer = _dict(d.get("printer"))
        temps = _dict(printer.get("temps"))
        pjob = _dict(printer.get("job"))
        djob = _dict(d.get("job"))
        job: JobView | None = None
        if pjob or djob:
            def pick(key: str) -> Any:
                v = pjob.get(key)
                return djob.get(key) if v is None else v

            progress = _num(pick("progress"))
            if progress is not None:
                progress = min(1.0, max(0.0, progress))
            job = JobView(
                id=djob.get("id", pjob.get("id")),
                name=str(djob.get("name") or pjob.get("name") or djob.get("file") or "?"),
                state=_str(djob.get("state")),
                layer=_layer(pick("layer")),
                layer_count=_int(pick("layer_count")),
                progress=progress,
                elapsed_s=_num(pjob.get("elapsed_s")),
                remaining_s=_num(pjob.get("remaining_s")),
                filament_mm=_num(pick("filament_mm")),
                reason=_str(djob.get("reason")),
            )
        queue = tuple(
            QueueRow(id=j.get("id"), name=str(j.get("name") or j.get("file") or "?"),
                     state=str(j.get("state") or "?"), reason=str(j.get("reason") or ""))
            for j in (d.get("queue") or []) if isinstance(j, dict)
        ) if isinstance(d.get("queue"), list) else ()
        daemon = _dict(d.get("daemon"))
        state = printer.get("state")
        return cls(
            printer_state=str(state) if state else "unknown",
            printer_connected=bool(printer.get("connected")),
            port=_str(printer.get("port")),
            hotend=Heater.read(temps.get("hotend")),
            bed=Heater.read(temps.get("bed")),
            job=job,
            queue=queue,
            version=_str(daemon.get("version")),
            inbox=_str(daemon.get("inbox")),
        )


def fmt_duration(seconds: float | None) -> str:
    """`1:02:03`, `2:03` or `--:--` when unknown."""
    if seconds is None or seconds < 0:
        return "--:--"
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def fmt_temp(heater: Heater) -> str:
    """`205.3 / 210 °C`, `21.0 °C` (no target) or `-- °C`."""
    actual = "--" if heater.actual is None else f"{heater.actual:5.1f}"
    if heater.target:
        return f"{actual} / {heater.target:.0f} °C"
    return f"{actual} °C (off)" if heater.target == 0 else f"{actual} °C"
