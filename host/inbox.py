"""The inbox: a drop folder watched for models (.stl, .obj, .3mf) and G-code (.gcode).

A file is taken only when it is complete: its size and mtime have not changed for `stable_s`
seconds, or it was renamed in from a name that marks a file being written. Such names (starting
with `.`, ending in `.tmp` or `.part`) are left alone. A sidecar `NAME.yaml` (or `.yml`) carries
the settings of the model `NAME.<ext>`; it may come just before or after the model, so a model
waits `sidecar_wait_s` for it. Taken files move to `processing/`; when their job ends the daemon
moves them to `done/` or `failed/` (under the names they came with, with `NAME.reason.txt` beside
a failed one). Anything else dropped in (an unknown type, a folder, a sidecar with no model after
`orphan_sidecar_s`) is taken too and reported as a failed arrival: nothing is silently ignored.

Events come from watchfiles (inotify); a rescan every `poll_s` seconds is the fallback when
watchfiles cannot watch (and a safety net when it can). Times in seconds (time.monotonic).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .config import InboxConfig

log = logging.getLogger("camber.inbox")

MODEL_SUFFIXES = (".stl", ".obj", ".3mf")
GCODE_SUFFIXES = (".gcode", ".gco", ".g")
SIDECAR_SUFFIXES = (".yaml", ".yml")
AREAS = ("processing", "done", "failed")


def is_being_written(name: str) -> bool:
    """Names that mark a file still being written: `.hidden`, `x.tmp`, `x.part`."""
    low = name.lower()
    return name.startswith(".") or low.endswith((".tmp", ".part"))


def kind_of(name: str) -> str:
    """"model", "gcode", "sidecar" or "other", from the file name's suffix."""
    low = name.lower()
    if low.endswith(MODEL_SUFFIXES):
        return "model"
    if low.endswith(GCODE_SUFFIXES):
        return "gcode"
    if low.endswith(SIDECAR_SUFFIXES):
        return "sidecar"
    return "other"


def _partial_target(name: str) -> str:
    """The name a file being written will get: `.x.stl` / `x.stl.part` / `x.stl.tmp` -> `x.stl`
    (rsync's `.x.stl.AbC123` gives `x.stl.AbC123`, matched by prefix)."""
    bare = name.lstrip(".")
    for suffix in (".tmp", ".part"):
        if bare.lower().endswith(suffix):
            bare = bare[: -len(suffix)]
    return bare


def _stem(name: str) -> str:
    return name.rsplit(".", 1)[0] if "." in name else name


def unique_path(folder: Path, name: str) -> Path:
    """`folder/name`, or `folder/stem-2.ext`, `-3` ... when that is taken."""
    p = folder / name
    if not p.exists() and not p.is_symlink():
        return p
    stem, dot, ext = name.rpartition(".")
    if not dot:
        stem, ext = name, ""
    n = 2
    while True:
        cand = folder / (f"{stem}-{n}.{ext}" if ext else f"{stem}-{n}")
        if not cand.exists() and not cand.is_symlink():
            return cand
        n += 1


@dataclass
class Arrival:
    """Files taken from the inbox as one job: the model (or G-code, or the thing that is not
    one) and its sidecar, both now under processing/. `problem` is set when the arrival cannot
    become a job (it is failed at once with that reason)."""

    name: str  # the name it was dropped as
    path: Path  # where it is now (processing/)
    kind: str  # model, gcode, sidecar, other
    sidecar: Path | None = None
    sidecar_name: str | None = None
    problem: str | None = None


@dataclass
class _Seen:
    signature: tuple[int, int]
    since: float
    stable_at: float | None = None
    renamed_in: bool = False


@dataclass
class Inbox:
    """The watcher. `on_arrival(arrival)` is called (in the event loop) for each taken job."""

    folder: Path
    cfg: InboxConfig
    on_arrival: Callable[[Arrival], None]
    _seen: dict[str, _Seen] = field(default_factory=dict)
    _wake: asyncio.Event | None = None
    watching: str = "polling"  # "watchfiles" once the watcher runs

    def __post_init__(self) -> None:
        self.folder = Path(self.folder)
        for area in ("", *AREAS):
            (self.folder / area).mkdir(parents=True, exist_ok=True)

    @property
    def processing(self) -> Path:
        """Where taken files wait while their job runs."""
        return self.folder / "processing"

    # --- the loop ----------------------------------------------------------------------------
    async def run(self, stop: asyncio.Event) -> None:
        """Scan on every file event and every `poll_s` until `stop` is set."""
        self._wake = asyncio.Event()
        watcher = None
        if not self.cfg.polling:
            watcher = asyncio.create_task(self._watch(stop))
        try:
            while not stop.is_set():
                try:
                    self.scan()
                except OSError as err:  # the folder vanished or is unreadable: say so, go on
                    log.error("inbox %s: cannot scan: %s", self.folder, err)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake.wait(), self.cfg.poll_s)
                self._wake.clear()
        finally:
            if watcher is not None:
                watcher.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await watcher

    async def _watch(self, stop: asyncio.Event) -> None:
        try:
            from watchfiles import Change, awatch
        except ImportError:  # pragma: no cover - watchfiles is a dependency
            log.warning("watchfiles is not installed: the inbox is polled every %ss",
                        self.cfg.poll_s)
            return
        try:
            async for changes in awatch(self.folder, stop_event=stop, recursive=False,
                                        debounce=100, step=20):
                self.watching = "watchfiles"
                gone = [_partial_target(Path(p).name) for c, p in changes
                        if c == Change.deleted and is_being_written(Path(p).name)]
                for c, p in changes:
                    name = Path(p).name
                    if c == Change.added and not is_being_written(name) and any(
                            t == name or t.startswith(name + ".") for t in gone):
                        self._note_renamed(name)
                if self._wake is not None:
                    self._wake.set()
        except Exception as err:  # inotify limits, odd file systems: fall back to polling
            self.watching = "polling"
            log.warning("inbox: file events unavailable (%s): polling every %ss", err,
                        self.cfg.poll_s)

    def _note_renamed(self, name: str) -> None:
        try:
            st = (self.folder / name).stat()
        except OSError:
            return
        now = time.monotonic()
        seen = self._seen.get(name)
        if seen is None or seen.stable_at is None:
            self._seen[name] = _Seen((st.st_size, st.st_mtime_ns), now, now, renamed_in=True)

    # --- one scan ----------------------------------------------------------------------------
    def scan(self, now: float | None = None) -> list[Arrival]:
        """Look at the folder once, take what is complete; returns the arrivals taken."""
        now = time.monotonic() if now is None else now
        present: dict[str, _Seen] = {}
        partial_stems: set[str] = set()
        for entry in os.scandir(self.folder):
            name = entry.name
            if name in AREAS and entry.is_dir(follow_symlinks=False):
                continue
            if is_being_written(name):
                partial_stems.add(_stem(_partial_target(name)))
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            sig = (st.st_size, st.st_mtime_ns)
            seen = self._seen.get(name)
            if seen is None or seen.signature != sig:
                seen = _Seen(sig, now)
            if seen.stable_at is None and (now - seen.since >= self.cfg.stable_s):
                seen.stable_at = now
            present[name] = seen
        self._seen = present

        stable = {n for n, s in present.items() if s.stable_at is not None}
        taken: list[Arrival | None] = []
        sidecars = {n for n in present if kind_of(n) == "sidecar"}
        claimed: set[str] = set()
        for name in sorted(stable):
            kind = kind_of(name)
            path = self.folder / name
            if path.is_symlink():
                taken.append(self._take(name, "other",
                                        problem="a symbolic link: drop the file itself"))
                continue
            if path.is_dir():
                taken.append(self._take(name, "other",
                                        problem="a folder: drop model or G-code files, "
                                                "not folders"))
                continue
            if kind == "sidecar":
                continue
            if kind == "other":
                taken.append(self._take(
                    name, kind, problem="not a model or G-code file (expected .stl, .obj, "
                                        ".3mf or .gcode, with an optional .yaml beside it)"))
                continue
            side = next((s for s in sorted(sidecars) if _stem(s) == _stem(name)
                         and s not in claimed), None)
            if side is not None and side not in stable:
                continue  # the sidecar is still being written
            if side is None:
                waited = now - (present[name].stable_at or now)
                if waited < self.cfg.sidecar_wait_s and _stem(name) not in partial_stems:
                    continue  # give a part.yaml a moment to follow
                if _stem(name) in partial_stems and waited < max(self.cfg.sidecar_wait_s,
                                                                 self.cfg.orphan_sidecar_s):
                    continue  # a sidecar for it is being written
            if side is not None:
                claimed.add(side)
            taken.append(self._take(name, kind, side))
        for side in sorted(sidecars - claimed):
            seen = present[side]
            if seen.stable_at is None or _stem(side) in partial_stems:
                continue
            if any(_stem(n) == _stem(side) for n in present if kind_of(n) != "sidecar"):
                continue  # its model is still being written
            if now - seen.stable_at >= self.cfg.orphan_sidecar_s:
                taken.append(self._take(
                    side, "sidecar",
                    problem=f"a settings file with no model beside it (expected "
                            f"{_stem(side)}.stl, .obj, .3mf or .gcode)"))
        arrivals = [a for a in taken if a is not None]
        for arrival in arrivals:
            self._seen.pop(arrival.name, None)
            if arrival.sidecar_name:
                self._seen.pop(arrival.sidecar_name, None)
            try:
                self.on_arrival(arrival)
            except Exception:  # one bad arrival must not stop the watcher
                log.exception("inbox: handling %s failed", arrival.name)
        return arrivals

    def _take(self, name: str, kind: str, sidecar: str | None = None,
              problem: str | None = None) -> Arrival | None:
        """Move `name` (and its sidecar, under the same new stem) into processing/; None when
        it vanished meanwhile."""
        dest = unique_path(self.processing, name)
        try:
            os.rename(self.folder / name, dest)
        except OSError as err:
            log.warning("inbox: cannot take %s: %s", name, err)
            return None
        side_dest = None
        if sidecar is not None:
            ext = sidecar.rsplit(".", 1)[1]
            side_dest = unique_path(self.processing, f"{_stem(dest.name)}.{ext}")
            try:
                os.rename(self.folder / sidecar, side_dest)
            except OSError as err:
                log.warning("inbox: cannot take %s: %s", sidecar, err)
                side_dest, sidecar = None, None
        log.info("inbox: took %s%s", name, f" with {sidecar}" if sidecar else "")
        return Arrival(name=name, path=dest, kind=kind, sidecar=side_dest,
                       sidecar_name=sidecar, problem=problem)

    # --- after a restart ---------------------------------------------------------------------
    def untaken(self, known: set[str]) -> list[Arrival]:
        """Files in processing/ that no job refers to (the daemon died while taking them)."""
        names = sorted(p.name for p in self.processing.iterdir()
                       if str(p) not in known and p.is_file())
        out: list[Arrival] = []
        sides = {n for n in names if kind_of(n) == "sidecar"}
        used: set[str] = set()
        for name in names:
            kind = kind_of(name)
            if kind == "sidecar":
                continue
            side = next((s for s in sorted(sides) if _stem(s) == _stem(name)), None)
            if side:
                used.add(side)
            problem = None
            if kind == "other":
                problem = "not a model or G-code file (expected .stl, .obj, .3mf or .gcode)"
            out.append(Arrival(name=name, path=self.processing / name, kind=kind,
                               sidecar=self.processing / side if side else None,
                               sidecar_name=side, problem=problem))
        for side in sorted(sides - used):
            out.append(Arrival(name=side, path=self.processing / side, kind="sidecar",
                               problem="a settings file with no model beside it"))
        return out

    # --- when a job ends ---------------------------------------------------------------------
    def finish(self, path: Path, name: str, ok: bool, reason: str = "",
               sidecar: Path | None = None, sidecar_name: str | None = None) -> Path:
        """Move a job's files to done/ or failed/ (with NAME.reason.txt); returns the new path
        of the main file."""
        area = self.folder / ("done" if ok else "failed")
        area.mkdir(exist_ok=True)
        dest = unique_path(area, name)
        if path.exists():
            shutil.move(str(path), dest)
        if sidecar is not None and sidecar.exists():
            shutil.move(str(sidecar), unique_path(area, sidecar_name or sidecar.name))
        if not ok:
            (area / f"{dest.name}.reason.txt").write_text(
                (reason or "failed") + "\n", encoding="utf-8")
        return dest
