"""Preparing a job for the printer, in a worker process: slice and check a model, or check a
G-code file. The daemon's event loop (which feeds the printer) never runs numpy.

:func:`prepare` is what runs in the worker: it returns a :class:`Prepared` (picklable) with the
G-code path and statistics, or the reason the job cannot print. It never raises for bad input.
:class:`Worker` runs it in a `spawn` ProcessPoolExecutor with a timeout (a stuck or crashed worker
process is replaced, and only that job fails).

Job settings (`part.yaml`, or the API's `settings`) have the names and values of `camber slice`'s
flags: profile, surface, layer_height (mm), perimeters, infill (fraction 0..1).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import multiprocessing
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import CamberError
from .yamlfile import read_yaml

log = logging.getLogger("camber.worker")

MAX_LINE = 95  # Marlin's MAX_CMD_SIZE is 96 with the terminator
_PRINTABLE = re.compile(r"[\x20-\x7e\t]*")


class JobSettings(BaseModel):
    """A job's slicing settings (None = the profile's or the slicer's default)."""

    model_config = ConfigDict(extra="forbid")

    profile: str | None = None
    surface: str | None = None
    layer_height: float | None = Field(None, gt=0, le=2.0)
    perimeters: int | None = Field(None, ge=0, le=50)
    infill: float | None = Field(None, ge=0, le=1)

    @field_validator("surface")
    @classmethod
    def _check_surface(cls, v: str | None) -> str | None:
        if v is not None:
            from camber.slicer.errors import SlicerInputError
            from camber.slicer.surfaces import parse_surface

            try:
                parse_surface(v)
            except SlicerInputError as err:
                raise ValueError(str(err)) from None
        return v


def validate_settings(data: Any, shown: str) -> dict[str, Any]:
    """Validate settings (already parsed) and return them without the unset keys."""
    from .profiles import format_validation_error

    if data is None:
        return {}
    if not isinstance(data, dict):
        raise CamberError("expected a mapping of settings (profile, surface, layer_height, "
                          "perimeters, infill)", shown)
    try:
        return JobSettings.model_validate(data).model_dump(exclude_none=True)
    except ValidationError as err:
        raise CamberError(format_validation_error(err), shown) from None


def read_sidecar(path: Path, shown: str | None = None) -> dict[str, Any]:
    """Read and validate a part.yaml (yaml.safe_load); CamberError with one line otherwise."""
    shown = shown or path.name
    return validate_settings(read_yaml(path, shown), shown)


@dataclass
class Prepared:
    """What the worker made of a job: `ok` with a G-code file, or a `reason` it cannot print."""

    ok: bool
    gcode: str | None = None
    reason: str = ""
    stats: dict[str, Any] = field(default_factory=dict)
    layer_count: int | None = None
    not_printable: bool = False  # refused by the clearance or reach check


def check_gcode(path: Path) -> Prepared:
    """Check a G-code file can be streamed as is: text, lines short enough, some commands."""
    commands = 0
    layers = 0
    est: float | None = None
    try:
        with path.open("rb") as f:
            for number, raw in enumerate(f, start=1):
                try:
                    line = raw.decode("ascii").rstrip("\r\n")
                except UnicodeDecodeError:
                    return Prepared(False, reason=f"line {number}: not G-code text "
                                                  "(bytes that are not ASCII)")
                if line.startswith(";LAYER:"):
                    layers += 1
                if line.startswith(";ESTIMATED_TIME_S:") or line.startswith(";TIME:"):
                    with contextlib.suppress(ValueError):
                        est = float(line.split(":", 1)[1])
                cmd = line.split(";", 1)[0].strip()
                if not cmd:
                    continue
                if not _PRINTABLE.fullmatch(cmd):
                    return Prepared(False, reason=f"line {number}: control characters in a "
                                                  "command")
                if len(cmd) > MAX_LINE - 12:  # room for N<n> and *<checksum>
                    return Prepared(False, reason=f"line {number}: command longer than "
                                                  f"{MAX_LINE - 12} characters")
                if not re.match(r"[GMTgmt]\d", cmd):
                    return Prepared(False, reason=f"line {number}: not a G-code command: "
                                                  f"{cmd[:30]!r}")
                commands += 1
    except OSError as err:
        return Prepared(False, reason=f"cannot read: {err}")
    if commands == 0:
        return Prepared(False, reason="no G-code commands in the file")
    stats: dict[str, Any] = {"commands": commands, "layers": layers}
    if est is not None:
        stats["est_time_s"] = est
    return Prepared(True, gcode=str(path), stats=stats, layer_count=layers or None)


def jsonable(data: dict[str, Any]) -> dict[str, Any]:
    """`data` made safe for JSON (numpy scalars become numbers, anything odd a string)."""
    import json

    def conv(v: Any) -> Any:
        item = getattr(v, "item", None)  # numpy scalars and 0-d arrays
        if callable(item):
            with contextlib.suppress(Exception):
                return item()
        tolist = getattr(v, "tolist", None)
        if callable(tolist):
            with contextlib.suppress(Exception):
                return tolist()
        return str(v)

    out: dict[str, Any] = json.loads(json.dumps(data, default=conv))
    return out


def _violation_text(report: Any) -> str:
    violations = list(getattr(report, "violations", []) or [])
    if not violations:
        return "not printable: the clearance check refused the toolpath"
    v = violations[0]
    more = f" ({len(violations)} violations in all)" if len(violations) > 1 else ""
    return (f"not printable: layer {v.layer} at x={v.x:.1f} y={v.y:.1f} z={v.z:.1f}: "
            f"{v.what} by {v.amount:.2f} {v.unit}{more}")


def slice_and_check(model: Path, out: Path, settings: dict[str, Any],
                    printer_profile: str) -> Prepared:
    """Slice a model with `settings`, check clearance and reach, write G-code to `out`."""
    from camber.slicer import pipeline
    from camber.slicer.errors import SlicerInputError

    from . import profiles

    try:
        prof = profiles.load(printer_profile)
        if settings.get("profile"):
            wanted = profiles.load(settings["profile"])
            if wanted.name != prof.name:
                return Prepared(False, reason=f"profile {settings['profile']!r} is not the "
                                              f"printer's profile {prof.name!r}")
        kwargs = {k: settings[k] for k in ("surface", "layer_height", "perimeters", "infill")
                  if settings.get(k) is not None}
        result = pipeline.slice_model(model, prof, pipeline.SliceSettings(**kwargs))
        report = result.report
        stats = dict(result.stats)
        if report is not None and not report.ok:
            return Prepared(False, reason=_violation_text(report), stats=stats,
                            not_printable=True)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        pipeline.write_gcode(result, tmp)
        tmp.replace(out)
    except (SlicerInputError, CamberError) as err:
        return Prepared(False, reason=str(err))
    except MemoryError:
        return Prepared(False, reason="the model is too large to slice (out of memory)")
    from .preview import index

    marks = len(index(out).layers)  # what the printer and the preview count: `;LAYER:` marks
    return Prepared(True, gcode=str(out), stats=stats, layer_count=marks or None)


def prepare(kind: str, path: str, out: str, settings: dict[str, Any],
            printer_profile: str) -> Prepared:
    """The worker's entry point: `kind` is "model" or "gcode". Never raises for bad input."""
    try:
        if kind == "gcode":
            result = check_gcode(Path(path))
        elif kind == "model":
            result = slice_and_check(Path(path), Path(out), settings, printer_profile)
        else:
            return Prepared(False, reason=f"cannot print a {kind} file")
        result.stats = jsonable(result.stats)
        return result
    except Exception as err:  # a slicer bug must fail this job, not the daemon
        return Prepared(False, reason=f"internal error while preparing: "
                                      f"{err.__class__.__name__}: {err}")


def _lower_priority() -> None:
    """Runs in the worker process at start: slicing yields the CPU to the daemon's process,
    whose threads feed the printer (on a 2-core Pi-class machine this matters)."""
    with contextlib.suppress(OSError, AttributeError):
        os.nice(10)


class Worker:
    """Runs :func:`prepare` in a worker process, one job at a time."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None

    def _get_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                initializer=_lower_priority)
        return self._pool

    def _discard_pool(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.kill()
        pool.shutdown(wait=False, cancel_futures=True)

    async def run(self, kind: str, path: str, out: str, settings: dict[str, Any],
                  printer_profile: str) -> Prepared:
        """Prepare one job in the worker process (a timeout or a dead worker fails the job)."""
        loop = asyncio.get_running_loop()
        fut = loop.run_in_executor(self._get_pool(), prepare, kind, path, out, settings,
                                   printer_profile)
        try:
            return await asyncio.wait_for(fut, self.timeout_s)
        except TimeoutError:
            self._discard_pool()
            return Prepared(False, reason=f"slicing took longer than {self.timeout_s:.0f} s")
        except concurrent.futures.process.BrokenProcessPool:
            self._discard_pool()
            return Prepared(False, reason="the slicer's worker process died (out of memory?)")

    def close(self) -> None:
        """Stop the worker process."""
        self._discard_pool()
