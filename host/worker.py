"""Preparing a job for the printer, in a worker process: slice and check a model, or check a
G-code file. The daemon's event loop (which feeds the printer) never runs numpy.

:func:`prepare` is what runs in the worker: it returns a :class:`Prepared` (picklable) with the
G-code path and statistics, or the reason the job cannot print. It never raises for bad input.
:class:`Worker` runs it in a `spawn` ProcessPoolExecutor with a timeout (a stuck or crashed worker
process is replaced, and only that job fails).

Job settings (`part.yaml`, or the API's `settings`) have the names and values of `camber slice`'s
flags: profile, surface, layer_height (mm), perimeters, infill (fraction 0..1). `profile` is a
shipped profile's name or the daemon's own configured profile, never a path.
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
    """Check a G-code file can be streamed as is, with the streamer's own rules
    (:func:`camber.host.jobfile.scan`: line length, `*`, layer marks, time estimate), and that it
    is G-code text: ASCII, no control characters, every command a G/M/T word."""
    from .jobfile import scan

    try:
        with path.open("rb") as f:
            for number, raw in enumerate(f, start=1):
                try:
                    line = raw.decode("ascii").rstrip("\r\n")
                except UnicodeDecodeError:
                    return Prepared(False, reason=f"line {number}: not G-code text "
                                                  "(bytes that are not ASCII)")
                cmd = line.split(";", 1)[0].strip()
                if not cmd:
                    continue
                if not _PRINTABLE.fullmatch(cmd):
                    return Prepared(False, reason=f"line {number}: control characters in a "
                                                  "command")
                if not re.match(r"[GMTgmt]\d", cmd):
                    return Prepared(False, reason=f"line {number}: not a G-code command: "
                                                  f"{cmd[:30]!r}")
        info = scan(path)  # what the printer will check again when it streams the file
    except OSError as err:
        return Prepared(False, reason=f"cannot read: {err}")
    except CamberError as err:
        return Prepared(False, reason=err.problem)
    if info.commands == 0:
        return Prepared(False, reason="no G-code commands in the file")
    stats: dict[str, Any] = {"commands": info.commands, "layers": info.layer_count}
    if info.estimated_s is not None:
        stats["est_time_s"] = info.estimated_s
    return Prepared(True, gcode=str(path), stats=stats, layer_count=info.layer_count or None)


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
        if settings.get("profile") and settings["profile"] != printer_profile:
            # a shipped name (see profile_problem), read from the shipped folder only
            wanted = profiles.load(profiles.shipped_dir() / f"{settings['profile']}.yaml")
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
    layers = stats.get("layers")  # the writer puts one `;LAYER:` mark per layer it sliced
    return Prepared(True, gcode=str(out), stats=stats,
                    layer_count=int(layers) if layers else None)


def profile_problem(settings: dict[str, Any], printer_profile: str) -> str | None:
    """Why a job's `profile` setting is refused, or None. A job may name a shipped profile or
    the daemon's own configured one, never a path: a name from an upload or a part.yaml must not
    make the daemon read (and echo errors from) an arbitrary file on the host."""
    from . import profiles

    wanted = settings.get("profile")
    if wanted is None or wanted == printer_profile:
        return None
    known = profiles.shipped_names()
    if isinstance(wanted, str) and wanted in known:
        return None
    shown = wanted if isinstance(wanted, str) and len(wanted) <= 60 else "(too long)"
    return (f"profile {shown!r} is not a shipped profile name (known: {', '.join(known)}); "
            "paths are not accepted in job settings")


def prepare(kind: str, path: str, out: str, settings: dict[str, Any],
            printer_profile: str) -> Prepared:
    """The worker's entry point: `kind` is "model" or "gcode". Never raises for bad input."""
    try:
        problem = profile_problem(settings, printer_profile)
        if problem is not None:
            return Prepared(False, reason=problem)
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
