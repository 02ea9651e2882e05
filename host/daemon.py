"""The daemon (`camber serve`): one asyncio process that ties the parts together.

It owns the printer link (:class:`camber.host.printer.Printer`, whose threads report events that
are handed to the loop with `call_soon_threadsafe`), the job store (SQLite), the inbox watcher,
the worker process that slices and checks, and the local API. Two loops run the jobs:

- the preparing loop takes the next `queued` job (queue order), slices and checks it in the worker
  process (or checks a G-code file) and marks it `ready` or `failed`;
- the printing loop starts the first `ready` job when the printer is connected and idle (and, with
  `jobs.require_confirmation`, after `POST /api/printer/start_next`), and records how it ended.

Bad input fails only its own job, with a reason. SIGTERM/SIGINT stop cleanly: a printing job is
paused (or finished, or cancelled: `jobs.on_shutdown`), never cut in the middle of a line.
After a crash the restarted daemon marks the job that was printing `interrupted` and re-takes
inbox files it had not finished taking.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import logging
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import DaemonConfig, parse_listen
from .errors import CamberError, RunFailed
from .inbox import Arrival, Inbox, kind_of
from .jobs import FINAL, Job, JobStore, JobStoreError
from .worker import Prepared, Worker, read_sidecar, validate_settings

log = logging.getLogger("camber.daemon")

DB_NAME = "jobs.sqlite3"
KEY_NAME = "api-key"
INFO_NAME = "daemon.json"
LOG_NAME = "camber.log"


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("camber")
    except PackageNotFoundError:
        return "0+unknown"


def load_or_make_key(data: Path) -> str:
    """The API key stored in the data folder, made (and stored, mode 0600) on first run."""
    path = data / KEY_NAME
    if path.is_file():
        key = path.read_text(encoding="utf-8").strip()
        if key:
            return key
    key = secrets.token_hex(16)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(key + "\n")
    return key


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the simulator child gets SIGTERM when the daemon dies (even by kill -9)."""
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


async def _in_daemon_thread(fn: Any, *args: Any) -> Any:
    """Run a blocking call in a daemon thread (one that cannot hold up the process's exit,
    unlike asyncio.to_thread's pool) and await its result."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[Any] = loop.create_future()

    def done(result: Any, error: BaseException | None) -> None:
        if fut.done():
            return
        if error is not None:
            fut.set_exception(error)
        else:
            fut.set_result(result)

    def body() -> None:
        try:
            result = fn(*args)
        except BaseException as err:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(done, None, err)
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(done, result, None)

    threading.Thread(target=body, name=f"camber-{getattr(fn, '__name__', 'call')}",
                     daemon=True).start()
    return await fut


class EventHub:
    """Fan-out of events to WebSocket clients: each gets a bounded queue; a client that falls
    too far behind is dropped (it gets None) instead of growing memory."""

    def __init__(self, size: int = 2000) -> None:
        self._subs: set[asyncio.Queue[dict[str, Any] | None]] = set()
        self._size = size

    def subscribe(self) -> asyncio.Queue[dict[str, Any] | None]:
        """A new queue that receives every event from now on."""
        q: asyncio.Queue[dict[str, Any] | None] = asyncio.Queue(self._size)
        self._subs.add(q)
        return q

    def unsubscribe(self, q: asyncio.Queue[dict[str, Any] | None]) -> None:
        """Stop sending to `q`."""
        self._subs.discard(q)

    def publish(self, kind: str, data: dict[str, Any]) -> None:
        """Send `{"type": kind, "data": data, "time": now}` to every subscriber."""
        event = {"type": kind, "data": data, "time": time.time()}
        for q in list(self._subs):
            try:
                q.put_nowait(event)
            except asyncio.QueueFull:
                self._subs.discard(q)
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
                q.put_nowait(None)

    def close(self) -> None:
        """Tell every subscriber that the stream ends."""
        for q in list(self._subs):
            with contextlib.suppress(asyncio.QueueFull):
                q.put_nowait(None)
        self._subs.clear()


@dataclass
class Simulator:
    """A `camber sim` child process the daemon started for `--printer sim`."""

    proc: subprocess.Popen[str]
    port: str
    log_path: Path

    def stop(self) -> None:
        """SIGTERM it and wait (SIGKILL after 10 s)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def start_simulator(cfg: DaemonConfig, data: Path, protocol: str) -> Simulator:
    """Start `camber sim marlin|dobot` with a link in the data folder; wait for its device."""
    p = cfg.printer
    link = data / "sim-printer"
    log_path = data / "sim-log.jsonl"
    cmd = [sys.executable, "-m", "camber.host.cli", "sim", "dobot" if protocol == "dobot"
           else "marlin", "--link", str(link), "--baud", str(p.sim_baud),
           "--time-scale", str(p.sim_time_scale), "--log", str(log_path),
           "--profile", p.profile]
    if p.sim_faults:
        cmd += ["--faults", p.sim_faults]
    err = (data / "sim.stderr").open("w", encoding="utf-8")
    # Its own process group: a Ctrl-C in the terminal reaches the daemon only, which pauses
    # the job cleanly and then stops the simulator. PR_SET_PDEATHSIG covers a killed daemon
    # (it fires when the thread that started the child ends: call this from the main thread).
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err,
                            text=True, preexec_fn=_die_with_parent, process_group=0)
    err.close()
    assert proc.stdout is not None
    first = proc.stdout.readline().strip()
    if not first or proc.poll() is not None:
        proc.kill()
        proc.wait(5)
        tail = (data / "sim.stderr").read_text(encoding="utf-8", errors="replace")[-300:]
        raise RunFailed(f"the simulator did not start: {tail.strip() or 'no output'}")
    port = str(link) if link.exists() else first
    log.info("simulator started (pid %d) on %s", proc.pid, port)
    return Simulator(proc, port, log_path)


class Daemon:
    """One `camber serve` process."""

    def __init__(self, cfg: DaemonConfig) -> None:
        self.cfg = cfg
        self.data = cfg.data_dir()
        self.inbox_dir = cfg.inbox_dir()
        self.uploads = self.data / "uploads"
        self.gcode_dir = self.data / "gcode"
        for folder in (self.data, self.uploads, self.gcode_dir):
            folder.mkdir(parents=True, exist_ok=True)
        self.version = _version()
        self.api_key = cfg.api.key or load_or_make_key(self.data)
        self.max_upload_bytes = int(cfg.api.max_upload_mb * 1024 * 1024)
        self.events = EventHub()
        self.store = JobStore(self.data / DB_NAME)
        self.inbox = Inbox(self.inbox_dir, cfg.inbox, self._on_arrival)
        self.worker = Worker(cfg.jobs.slice_timeout_s)
        self.printer: Any = None
        self.sim: Simulator | None = None
        self.api_url = ""
        self.started = time.time()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = asyncio.Event()
        self._wake_prepare = asyncio.Event()
        self._wake_print = asyncio.Event()
        self._confirmed = False
        self._printing: Job | None = None
        self._shutting_down = False
        self._signals = 0
        self._last_progress_write = 0.0
        self._profile_protocol = "marlin"
        self._link_up = False  # connected once: from then on the Printer reconnects itself

    # --- what the API calls ------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        """`GET /api/status`."""
        active = self.store.active()
        printer = self.printer_status()
        job = active.to_dict() if active else None
        live = printer.get("job")
        if job is not None and isinstance(live, dict):  # fresher than the database's copy
            for k in ("progress", "layer", "layer_count"):
                if live.get(k) is not None:
                    job[k] = live[k]
            job["elapsed_s"] = live.get("elapsed_s")
            job["remaining_s"] = live.get("remaining_s")
        return {
            "printer": printer,
            "job": job,
            "queue": [j.to_dict() for j in self.store.queue()],
            "daemon": {"version": self.version, "uptime_s": round(time.time() - self.started, 1),
                       "inbox": str(self.inbox_dir), "data": str(self.data),
                       "inbox_watch": self.inbox.watching,
                       "require_confirmation": self.cfg.jobs.require_confirmation,
                       "confirmed": self._confirmed},
        }

    def printer_status(self) -> dict[str, Any]:
        """The printer's status (a disconnected one when there is no printer object yet)."""
        if self.printer is not None:
            try:
                d: dict[str, Any] = self.printer.status().to_dict()
                return d
            except Exception as err:  # a link bug must not break the API
                log.warning("printer status failed: %s", err)
        return {"connected": False, "state": "disconnected", "port": self.cfg.printer.port,
                "temps": {}, "position": None, "job": None}

    def snapshot_events(self) -> list[dict[str, Any]]:
        """What a new WebSocket client is sent first: printer state and the queue."""
        now = time.time()
        return [{"type": "state", "data": self.printer_status(), "time": now},
                {"type": "queue", "data": self._queue_data(), "time": now}]

    def check_settings(self, settings: Any) -> dict[str, Any]:
        """Validate an upload's settings (CamberError with one line)."""
        return validate_settings(settings, "settings")

    def add_job(self, path: Path, name: str, origin: str,
                settings: dict[str, Any] | None = None) -> Job:
        """Queue a job for a file already stored in the data folder."""
        job = self.store.add(name, str(path), origin, source=name, settings=settings or {})
        log.info("job %d: %s queued (%s)", job.id, name, origin)
        self._changed(job)
        return job

    def add_failed_upload(self, name: str, origin: str, reason: str) -> Job:
        """Record an upload that cannot become a job (so it is in the history)."""
        job = self.store.add(name, "", origin, source=name, state="failed", reason=reason)
        log.warning("job %d: %s refused: %s", job.id, name, reason)
        self._changed(job)
        return job

    async def cancel_job(self, job_id: int) -> None:
        """Cancel a job: a pending one leaves the queue, a printing one is cancelled on the
        printer (heaters off, head lifted, per profile)."""
        job = self.store.get(job_id)
        if job.state in ("printing", "paused"):
            if self.printer is None:
                raise RuntimeError("no printer")
            await asyncio.to_thread(self.printer.cancel)
            return
        job = self.store.cancel(job_id)
        self._finish_files(job)
        self._changed(job)

    def move_job(self, job_id: int, position: int) -> list[Job]:
        """Reorder the queue."""
        queue = self.store.move(job_id, position)
        self.events.publish("queue", self._queue_data())
        return queue

    async def preview(self, job_id: int, layer: int) -> dict[str, Any]:
        """A layer's polylines from the job's G-code (read in a thread: files can be big)."""
        from . import preview

        job = self.store.get(job_id)
        if not job.gcode:
            raise FileNotFoundError(f"job {job_id} has no G-code yet ({job.state})")
        return await asyncio.to_thread(preview.layer_paths, job.gcode, layer)

    async def printer_action(self, action: str) -> None:
        """connect, pause, resume, cancel, emergency_stop, start_next."""
        if action == "start_next":
            self._confirmed = True
            self._wake_print.set()
            log.info("start of the next job confirmed")
            return
        if action == "connect":
            if not await self._connect_once(fresh=True):
                raise RuntimeError(f"cannot connect to {self.cfg.printer.port}")
            return
        if self.printer is None:
            raise RuntimeError("no printer link")
        method = getattr(self.printer, action)
        await asyncio.to_thread(method)
        log.info("printer: %s", action)

    async def console(self, line: str) -> None:
        """Send one console line to the printer (replies come as console events)."""
        if self.printer is None or not self.printer_status().get("connected"):
            raise RuntimeError("the printer is not connected")
        await asyncio.to_thread(self.printer.send_console, line)

    # --- jobs arriving -----------------------------------------------------------------------
    def _on_arrival(self, a: Arrival) -> None:
        """The inbox took files: make a job of them (or a failed one with the reason)."""
        sidecar = str(a.sidecar) if a.sidecar else None
        settings: dict[str, Any] = {}
        problem = a.problem
        if problem is None and a.sidecar is not None:
            try:
                settings = read_sidecar(a.sidecar, a.sidecar_name)
            except CamberError as err:
                problem = err.line()
        if problem is not None:
            job = self.store.add(a.name, str(a.path), "inbox", source=a.name, sidecar=sidecar,
                                 state="failed", reason=problem)
            log.warning("job %d: %s failed: %s", job.id, a.name, problem)
            self._finish_files(job)
        else:
            job = self.store.add(a.name, str(a.path), "inbox", source=a.name, sidecar=sidecar,
                                 settings=settings)
            log.info("job %d: %s queued from the inbox%s", job.id, a.name,
                     f" with {a.sidecar_name}" if a.sidecar_name else "")
        self._changed(job)

    def _finish_files(self, job: Job) -> None:
        """Move an inbox job's files to done/ or failed/ (with the reason) once it ended."""
        if job.origin != "inbox" or not job.file:
            return
        path = Path(job.file)
        if path.parent != self.inbox.processing:
            return
        side = Path(job.sidecar) if job.sidecar else None
        side_name = None
        if side is not None:
            side_name = job.name.rsplit(".", 1)[0] + side.suffix
        ok = job.state == "done"
        reason = job.reason if job.state == "failed" else f"{job.state}: {job.reason}"
        try:
            dest = self.inbox.finish(path, job.name, ok, reason, side, side_name)
        except OSError as err:
            log.error("job %d: cannot move %s: %s", job.id, path, err)
            return
        self.store.update(job.id, file=str(dest), sidecar=None)

    def _changed(self, job: Job) -> None:
        job = self.store.get(job.id)
        self.events.publish("job", job.to_dict())
        self.events.publish("queue", self._queue_data())
        self._wake_prepare.set()
        self._wake_print.set()

    def _queue_data(self) -> dict[str, Any]:
        return {"queue": [j.to_dict() for j in self.store.queue()]}

    def _set(self, job: Job, state: str, reason: str = "", **fields: Any) -> Job:
        job = self.store.set_state(job.id, state, reason, **fields)
        if state in FINAL:
            self._finish_files(job)
            job = self.store.get(job.id)
        self._changed(job)
        return job

    async def _guarded(self, name: str, loop_fn: Any) -> None:
        """Run one of the daemon's loops; a bug in it is logged and the loop restarts
        instead of stopping the daemon."""
        while not self._stop.is_set():
            try:
                await loop_fn()
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("%s loop failed; restarting it", name)
                self.events.publish("log", {"level": "error",
                                            "message": f"internal error in the {name} loop"})
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), 1.0)
            else:
                return

    # --- the preparing loop ------------------------------------------------------------------
    async def _prepare_loop(self) -> None:
        while not self._stop.is_set():
            queued = [j for j in self.store.queue() if j.state == "queued"]
            if not queued:
                self._wake_prepare.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake_prepare.wait(), 2.0)
                continue
            job = self._set(queued[0], "slicing", "preparing")
            try:
                await self._prepare(job)
            except asyncio.CancelledError:
                raise
            except Exception as err:  # a daemon bug fails this job, not the queue
                log.exception("job %d: preparing failed", job.id)
                with contextlib.suppress(Exception):
                    self._set(job, "failed", f"internal error while preparing: "
                                             f"{err.__class__.__name__}: {err}")

    async def _prepare(self, job: Job) -> None:
        """Slice and check (or check) one job in the worker process; ready or failed."""
        kind = kind_of(job.name) if kind_of(job.name) != "other" else kind_of(job.file)
        out = self.gcode_dir / f"{job.id}.gcode"
        log.info("job %d: preparing %s (%s)", job.id, job.name, kind)
        t0 = time.monotonic()
        result: Prepared = await self.worker.run(kind, job.file, str(out), job.settings,
                                                 self.cfg.printer.profile)
        took = time.monotonic() - t0
        current = self.store.get(job.id)
        if current.state != "slicing":  # cancelled meanwhile
            return
        stats = {**result.stats, "prepare_s": round(took, 2)}
        if result.ok:
            self._set(job, "ready", f"prepared in {took:.1f} s", gcode=result.gcode,
                      stats=stats, layer_count=result.layer_count)
            log.info("job %d: ready (%.1f s)", job.id, took)
        else:
            self._set(job, "failed", result.reason, stats=stats)
            log.warning("job %d: failed: %s", job.id, result.reason)

    # --- the printing loop -------------------------------------------------------------------
    def _can_start(self) -> bool:
        if self._stop.is_set() or self.printer is None or self._printing is not None:
            return False
        st = self.printer_status()
        if not st.get("connected") or st.get("state") != "idle":
            return False
        return not (self.cfg.jobs.require_confirmation and not self._confirmed)

    async def _print_loop(self) -> None:
        while not self._stop.is_set():
            ready = [j for j in self.store.queue() if j.state == "ready"]
            if not ready or not self._can_start():
                self._wake_print.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake_print.wait(), 1.0)
                continue
            self._confirmed = False
            job = ready[0]
            try:
                await self._print(job)
            except asyncio.CancelledError:
                raise
            except Exception as err:  # a daemon bug fails this job, not the queue
                log.exception("job %d: printing failed", job.id)
                self._printing = None
                with contextlib.suppress(Exception):
                    if self.store.get(job.id).state not in FINAL:
                        self._set(job, "failed", f"internal error while printing: "
                                                 f"{err.__class__.__name__}: {err}")

    async def _print(self, job: Job) -> None:
        assert job.gcode is not None
        job = self._set(job, "printing", "streaming", progress=0.0, layer=None)
        self._printing = job
        log.info("job %d: printing %s", job.id, job.gcode)
        try:
            await asyncio.to_thread(self.printer.start_job, job.gcode, job.name)
            outcome = await _in_daemon_thread(self.printer.wait_job)
        except Exception as err:  # a link that cannot start the job fails this job only
            self._printing = None
            self._set(job, "failed", f"could not stream: {err}")
            log.warning("job %d: could not stream: %s", job.id, err)
            return
        self._printing = None
        current = self.store.get(job.id)
        if current.state in FINAL:  # marked interrupted by the shutdown meanwhile
            return
        state = outcome.state if outcome.state in ("done", "failed", "cancelled") else "failed"
        stats = {**current.stats, **{f"print_{k}": v for k, v in (outcome.stats or {}).items()}}
        reason = outcome.reason or ("printed" if state == "done" else state)
        self._set(job, state, reason, stats=stats,
                  progress=1.0 if state == "done" else current.progress)
        log.info("job %d: %s (%s)", job.id, state, reason)

    # --- printer events (from the printer's threads) -----------------------------------------
    def _on_printer_event(self, event: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._handle_event, event.kind, dict(event.data or {}))

    def _handle_event(self, kind: str, data: dict[str, Any]) -> None:
        if kind == "job_done":
            self.events.publish("log", {"level": "info", "message":
                                        f"job {data.get('state')}: {data.get('reason', '')}"})
            return
        self.events.publish(kind, data)
        if kind == "progress" and self._printing is not None:
            now = time.monotonic()
            if now - self._last_progress_write >= 1.0:
                self._last_progress_write = now
                fields: dict[str, Any] = {}
                if isinstance(data.get("progress"), int | float):
                    fields["progress"] = float(data["progress"])
                if isinstance(data.get("layer"), int):
                    fields["layer"] = data["layer"]
                if isinstance(data.get("layer_count"), int):
                    fields["layer_count"] = data["layer_count"]
                with contextlib.suppress(JobStoreError):
                    self.store.update(self._printing.id, **fields)
        if kind == "state":
            self._wake_print.set()
            job = self._printing
            new = data.get("state")
            if job is not None and new in ("paused", "printing"):
                with contextlib.suppress(JobStoreError):
                    current = self.store.get(job.id)
                    if current.state in ("printing", "paused") and current.state != new:
                        self._set(current, str(new), "paused" if new == "paused" else "resumed")

    # --- the printer link --------------------------------------------------------------------
    async def _connect_once(self, fresh: bool = False) -> bool:
        """Connect the printer (after a disconnect first when `fresh`: a user's request to
        start over from an error). Once connected, the Printer reopens a vanished port by
        itself."""
        if self.printer is None:
            return False
        st = self.printer_status()
        if st.get("connected") and st.get("state") in ("idle", "printing", "paused"):
            return True
        try:
            if fresh:
                await asyncio.to_thread(self.printer.disconnect)
            await asyncio.to_thread(self.printer.connect, self.cfg.printer.connect_timeout_s)
        except Exception as err:
            self._link_up = False  # the connect loop tries again
            log.warning("printer: cannot connect to %s: %s", self.cfg.printer.port, err)
            self.events.publish("log", {"level": "warning",
                                        "message": f"cannot connect: {err}"})
            return False
        log.info("printer: connected on %s", self.printer_status().get("port"))
        self._link_up = True
        self._wake_print.set()
        return True

    async def _connect_loop(self) -> None:
        """Connect at start, every few seconds until it works (after that the Printer
        itself reopens a port that vanished)."""
        while not self._stop.is_set():
            if not self._link_up:
                await self._connect_once()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 3.0)

    def _make_printer(self) -> None:
        from . import profiles
        from .printer import Printer

        prof = profiles.load(self.cfg.printer.profile)
        self._profile_protocol = prof.protocol
        port = self.cfg.printer.port
        if port == "sim":
            self.sim = start_simulator(self.cfg, self.data, prof.protocol)
            port = self.sim.port
        self.printer = Printer(port, prof, baud=self.cfg.printer.baud,
                               on_event=self._on_printer_event)

    # --- start and stop ----------------------------------------------------------------------
    def _recover(self) -> None:
        for job in self.store.recover():
            log.warning("job %d: %s after a restart: %s", job.id, job.state, job.reason)
            if job.state in FINAL:
                self._finish_files(job)
        for job in self.store.all_jobs(FINAL):  # died between the end of a job and moving files
            self._finish_files(job)
        for arrival in self.inbox.untaken(self.store.known_files()):
            log.warning("inbox: re-taking %s (not finished taking before a restart)",
                        arrival.name)
            self._on_arrival(arrival)

    def cleanup_files(self, now: float | None = None) -> int:
        """Delete the G-code and uploads of jobs that ended more than `keep_files_days` ago
        (their records stay). Returns how many files went."""
        days = self.cfg.jobs.keep_files_days
        if days <= 0:
            return 0
        cutoff = (time.time() if now is None else now) - days * 86400
        gone = 0
        for job in self.store.all_jobs(FINAL):
            if job.finished is None or job.finished > cutoff:
                continue
            for attr, folder in (("gcode", self.gcode_dir), ("file", self.uploads)):
                value = getattr(job, attr)
                if not value or Path(value).parent != folder:
                    continue
                with contextlib.suppress(FileNotFoundError):
                    Path(value).unlink()
                    gone += 1
                if attr == "gcode":
                    self.store.update(job.id, gcode=None)
        if gone:
            log.info("removed %d files of jobs that ended over %g days ago", gone, days)
        return gone

    async def _cleanup_loop(self) -> None:
        while not self._stop.is_set():
            self.cleanup_files()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 6 * 3600)

    def _on_signal(self, signum: int) -> None:
        self._signals += 1
        name = signal.Signals(signum).name
        if self._signals == 1:
            log.info("%s: shutting down (job on shutdown: %s)", name, self.cfg.jobs.on_shutdown)
        else:
            log.info("%s again: stopping now", name)
        self._stop.set()

    async def _shutdown_job(self) -> None:
        """What SIGTERM does to a printing job (jobs.on_shutdown)."""
        job = self._printing
        if job is None or self.printer is None:
            return
        mode = self.cfg.jobs.on_shutdown
        if mode == "finish":
            log.info("job %d: letting it finish before stopping (signal again to pause)", job.id)
            seen = self._signals
            while self._printing is not None and self._signals == seen:
                await asyncio.sleep(0.2)
            if self._printing is None:
                return
            mode = "pause"
        current = self.store.get(job.id)
        try:
            if mode == "cancel":
                await asyncio.to_thread(self.printer.cancel)
            else:
                await asyncio.to_thread(self.printer.pause)
        except Exception as err:
            log.warning("printer: %s at shutdown failed: %s", mode, err)
        what = "cancelled" if mode == "cancel" else "paused"
        self._set(current, "interrupted",
                  f"the daemon was stopped: {what} at {current.progress * 100:.0f}% "
                  f"(layer {current.layer})")

    async def run(self) -> int:
        """Run until SIGTERM/SIGINT; returns the exit code."""
        from aiohttp import web

        from .api import make_app

        self._loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._loop.add_signal_handler(sig, self._on_signal, sig)
        self._recover()
        host, port = parse_listen(self.cfg.api.listen)
        runner = web.AppRunner(make_app(self), access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, host, port)
        try:
            await site.start()
        except OSError as err:
            await runner.cleanup()
            raise CamberError(f"cannot listen on {host}:{port}: {err.strerror or err}",
                              "api.listen") from None
        server = getattr(site, "_server", None)
        sockets = getattr(server, "sockets", None) or []
        real_port = sockets[0].getsockname()[1] if sockets else port
        shown_host = f"[{host}]" if ":" in host else host
        self.api_url = f"http://{shown_host}:{real_port}"
        tasks: list[asyncio.Task[None]] = []
        try:
            self._make_printer()  # in the main thread: see start_simulator
            info = {"pid": os.getpid(), "api": self.api_url, "started": self.started,
                    "inbox": str(self.inbox_dir), "printer": self.cfg.printer.port}
            (self.data / INFO_NAME).write_text(json.dumps(info), encoding="utf-8")
            sim = (f" sim_log={self.sim.log_path} sim_pid={self.sim.proc.pid}" if self.sim
                   else "")
            print(f"camber serve: api={self.api_url} key={self.api_key} "
                  f"inbox={self.inbox_dir} data={self.data} "
                  f"printer={self.printer.port if self.printer else '-'}{sim} pid={os.getpid()}",
                  flush=True)
            log.info("listening on %s; inbox %s; data %s", self.api_url, self.inbox_dir,
                     self.data)
            tasks = [asyncio.create_task(self._guarded(name, fn)) for name, fn in (
                ("inbox", lambda: self.inbox.run(self._stop)), ("prepare", self._prepare_loop),
                ("print", self._print_loop), ("connect", self._connect_loop),
                ("cleanup", self._cleanup_loop))]
            stop_wait = asyncio.create_task(self._stop.wait())
            done, _ = await asyncio.wait({stop_wait, *tasks},
                                         return_when=asyncio.FIRST_COMPLETED)
            for t in done:
                if t is not stop_wait and t.exception() is not None:
                    log.error("daemon task failed: %r", t.exception())
            stop_wait.cancel()
            self._stop.set()
            await self._shutdown_job()
        finally:
            self._shutting_down = True
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            self.worker.close()
            if self.printer is not None:
                with contextlib.suppress(Exception):
                    await asyncio.wait_for(asyncio.to_thread(self.printer.disconnect), 15)
            if self.sim is not None:
                await asyncio.to_thread(self.sim.stop)
            self.events.close()
            await runner.cleanup()
            (self.data / INFO_NAME).unlink(missing_ok=True)
            self.store.close()
            log.info("stopped")
        return 0


def setup_logging(data: Path, level: str, verbosity: int) -> None:
    """Log to `<data>/camber.log` and to stderr."""
    lvl = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING}[level]
    if verbosity >= 2:
        lvl = logging.DEBUG
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    root = logging.getLogger("camber")
    root.setLevel(lvl)
    root.propagate = False
    for h in list(root.handlers):
        root.removeHandler(h)
    fh = logging.FileHandler(data / LOG_NAME, encoding="utf-8")
    sh = logging.StreamHandler(sys.stderr)
    for h in (fh, sh):
        h.setFormatter(fmt)
        root.addHandler(h)


def serve(cfg: DaemonConfig, verbosity: int = 0) -> int:
    """Run the daemon in this process until it is stopped."""
    data = cfg.data_dir()
    try:
        data.mkdir(parents=True, exist_ok=True)
        cfg.inbox_dir().mkdir(parents=True, exist_ok=True)
        setup_logging(data, cfg.log_level, verbosity)
    except OSError as err:
        raise CamberError(f"cannot use this folder: {err.strerror or err}",
                          err.filename or data) from None

    async def main() -> int:
        daemon = Daemon(cfg)
        return await daemon.run()

    return asyncio.run(main())
