"""`camber demo`: a simulated printer, the daemon and the dashboard in one go.

It writes a daemon config into a fresh folder (a temp dir unless `--dir`), starts `camber serve`
with `printer: sim` (the daemon starts the simulator, time-scaled) on a free port, reads the real
address and key from the daemon's start-up line, drops a generated sample part (a domed block,
with a part.yaml naming a non-planar surface) into the inbox and opens the dashboard, or, with
`--headless`, follows the job over the API and exits 0 when it printed.

The daemon runs in its own process group, which is killed when the demo ends: normally, on
SIGTERM/SIGINT, and on SIGHUP when the terminal closes; on Linux the daemon also gets SIGTERM if
the demo dies outright (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from .errors import RunFailed
from .tui.client import DaemonClient, DaemonError, DaemonUnreachable, parse_startup_line

PART_NAME = "camber-demo-dome"
SURFACE = "quadratic:A=-0.01,B=-0.01"
FINAL_STATES = ("done", "failed", "cancelled", "interrupted")


def sample_part(size: float = 20.0, height: float = 6.0,
                a: float = -0.01, b: float = -0.01) -> Any:
    """A domed block as a trimesh mesh: a `size` x `size` base at z = 0 whose top follows
    z = height + a x^2 + b y^2 (x, y from the centre), the surface the demo slices along.

    Built from a subdivided box whose vertices are stretched vertically, column by column, so it
    stays watertight and never folds.
    """
    import numpy as np
    import trimesh

    box = trimesh.creation.box(extents=(size, size, height))
    for _ in range(4):
        box = box.subdivide()
    v = np.array(box.vertices, dtype=float)
    v[:, 2] += height / 2  # base on z = 0
    top = height + a * v[:, 0] ** 2 + b * v[:, 1] ** 2
    v[:, 2] *= top / height
    return trimesh.Trimesh(vertices=v, faces=box.faces, process=True)


def write_sample(folder: Path, name: str = PART_NAME) -> tuple[Path, Path]:
    """Write `<name>.stl` and `<name>.yaml` (its settings: profile, surface, layer height) into
    `folder`; returns both paths."""
    folder.mkdir(parents=True, exist_ok=True)
    mesh = sample_part()
    stl = folder / f"{name}.stl"
    mesh.export(stl)
    sidecar = folder / f"{name}.yaml"
    sidecar.write_text(
        "# The camber demo part: a domed block sliced along the dome's own surface.\n"
        "profile: marlin-generic\n"
        f"surface: \"{SURFACE}\"\n"
        "layer_height: 0.3\n"
        "perimeters: 2\n"
        "infill: 0.15\n",
        encoding="utf-8",
    )
    return stl, sidecar


def _pdeathsig() -> None:
    """In the child before exec: own process group already (start_new_session); ask Linux to
    SIGTERM it when the demo dies."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Daemon:
    """A running `camber serve` child: its process, address, key and inbox."""

    proc: subprocess.Popen[bytes]
    url: str
    key: str | None
    inbox: Path
    log: Path


class Demo:
    """One demo run: a folder, a daemon (with its simulator) and the sample job."""

    def __init__(self, folder: Path | None, keep: bool, time_scale: float,
                 say: Callable[[str], None] = print) -> None:
        self.own_folder = folder is None
        if folder is None:
            self.folder = Path(tempfile.mkdtemp(prefix="camber-demo-"))
        else:  # a fresh run folder inside it, so that runs one after another never mix
            stamp = time.strftime("%Y%m%d-%H%M%S")
            self.folder = folder / f"{stamp}-{os.getpid()}"
        self.keep = keep or not self.own_folder
        self.time_scale = time_scale
        self.say = say
        self.daemon: Daemon | None = None

    # --- the daemon ---------------------------------------------------------------------------
    def write_config(self) -> Path:
        """The daemon's config: simulator printer, free port, a fresh key, this folder."""
        self.folder.mkdir(parents=True, exist_ok=True)
        cfg = self.folder / "camber.yaml"
        cfg.write_text(
            "# written by camber demo\n"
            "data: data\n"
            "printer:\n"
            "  port: sim\n"
            "  profile: marlin-generic\n"
            f"  sim_time_scale: {self.time_scale}\n"
            "api:\n"
            "  listen: 127.0.0.1:0\n"
            f"  key: {secrets.token_hex(12)}\n"
            "inbox:\n"
            "  stable_s: 0.3\n"
            "  sidecar_wait_s: 1.0\n",
            encoding="utf-8",
        )
        return cfg

    def start_daemon(self, timeout: float = 60.0) -> Daemon:
        """Start `camber serve --config ...` in its own process group; wait for its start-up
        line (the real port and key)."""
        cfg = self.write_config()
        out = self.folder / "serve.stdout"
        log = self.folder / "serve.stderr"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with out.open("wb") as fout, log.open("wb") as ferr:
            proc = subprocess.Popen(
                [sys.executable, "-m", "camber.host.cli", "serve", "--config", str(cfg)],
                stdin=subprocess.DEVNULL, stdout=fout, stderr=ferr, cwd=self.folder, env=env,
                start_new_session=True, preexec_fn=_pdeathsig,
            )
        self.daemon = None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in out.read_text(encoding="utf-8", errors="replace").splitlines():
                found = parse_startup_line(line)
                if found is not None:
                    inbox = Path(found.inbox) if found.inbox else self.folder / "data" / "inbox"
                    self.daemon = Daemon(proc, found.api, found.key, inbox, log)
                    return self.daemon
            if proc.poll() is not None:
                raise RunFailed(f"the daemon exited with {proc.returncode} before it started: "
                                f"{_tail(log)}")
            time.sleep(0.1)
        self.stop()
        raise RunFailed(f"the daemon printed no start-up line in {timeout:.0f} s: {_tail(log)}")

    def drop_sample(self) -> Path:
        """Write the sample part, then move it into the inbox (sidecar first, model renamed in
        last, so the watcher sees complete files)."""
        assert self.daemon is not None
        staging = self.folder / "staging"
        stl, sidecar = write_sample(staging)
        inbox = self.daemon.inbox
        inbox.mkdir(parents=True, exist_ok=True)
        os.replace(sidecar, inbox / sidecar.name)
        os.replace(stl, inbox / stl.name)
        return inbox / stl.name

    def kill_children(self) -> None:
        """SIGTERM the daemon's process group (no waiting; safe in a signal handler)."""
        if self.daemon is not None and self.daemon.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.daemon.proc.pid, signal.SIGTERM)

    def stop(self, grace: float = 15.0) -> None:
        """End the daemon's process group (SIGTERM, then SIGKILL) and remove a temp folder."""
        d = self.daemon
        if d is not None:
            self.kill_children()
            try:
                d.proc.wait(grace)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(d.proc.pid, signal.SIGKILL)
                d.proc.wait(5)
            # Anything left in the group (the simulator) goes too.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(d.proc.pid, signal.SIGKILL)
        if not self.keep:
            shutil.rmtree(self.folder, ignore_errors=True)

    # --- following the job ------------------------------------------------------------------
    async def follow(self, name: str, timeout: float) -> tuple[str, str]:
        """Follow the demo job over the API until it ends; returns (state, reason)."""
        assert self.daemon is not None
        client = DaemonClient(self.daemon.url, self.daemon.key)
        deadline = time.monotonic() + timeout
        last = ""
        try:
            while time.monotonic() < deadline:
                if self.daemon.proc.poll() is not None:
                    return ("daemon-exited",
                            f"the daemon exited with {self.daemon.proc.returncode}: "
                            f"{_tail(self.daemon.log)}")
                try:
                    jobs = await client.jobs()
                except (DaemonUnreachable, DaemonError) as err:
                    jobs = []
                    line = f"waiting for the daemon: {err}"
                    if line != last:
                        self.say(f"camber demo: {line}")
                        last = line
                job = _find_job(jobs, name)
                if job is not None:
                    state = str(job.get("state"))
                    line = _job_line(job)
                    if line != last:
                        self.say(f"camber demo: {line}")
                        last = line
                    if state in FINAL_STATES:
                        return state, str(job.get("reason") or "")
                await asyncio.sleep(0.5)
            return "timeout", f"the print did not finish within {timeout:.0f} s"
        finally:
            await client.close()


def _find_job(jobs: list[dict[str, Any]], name: str) -> dict[str, Any] | None:
    for j in reversed(jobs):
        if name in str(j.get("name") or "") or name in str(j.get("file") or ""):
            return j
    return None


def _job_line(job: dict[str, Any]) -> str:
    parts = [f"job #{job.get('id')} {job.get('name') or job.get('file')}: {job.get('state')}"]
    layer, count = job.get("layer"), job.get("layer_count")
    if isinstance(layer, int) and layer >= 0 and isinstance(count, int) and count:
        parts.append(f"layer {layer + 1} of {count}")
    if job.get("reason") and job.get("state") in FINAL_STATES:
        parts.append(f"({job['reason']})")
    return " ".join(parts)


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return "no log"
    return " | ".join(text[-lines:]) or "no output"


def run(folder: str | None, keep: bool, headless: bool, exit_when_done: bool,
        time_scale: float, timeout: float) -> int:
    """The `camber demo` command; returns the exit code."""
    demo = Demo(Path(folder).resolve() if folder else None, keep, time_scale)
    previous: dict[int, Any] = {}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        demo.kill_children()
        raise SystemExit(128 + signum)

    for sig in (signal.SIGHUP, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        d = demo.start_daemon()
        print(f"camber demo: daemon pid={d.proc.pid} api={d.url} inbox={d.inbox} "
              f"folder={demo.folder}", flush=True)
        dropped = demo.drop_sample()
        print(f"camber demo: dropped {dropped.name} (+ {PART_NAME}.yaml, surface {SURFACE})",
              flush=True)
        if headless:
            if not exit_when_done:
                print("camber demo: --headless without --exit-when-done follows the print "
                      "until it ends", flush=True)
            state, reason = asyncio.run(demo.follow(PART_NAME, timeout))
            if state == "done":
                print("camber demo: the print completed", flush=True)
                return 0
            raise RunFailed(f"the demo print ended {state}" + (f": {reason}" if reason else ""))
        from .tui.app import DashboardApp

        app = DashboardApp(d.url, d.key, intro=[
            f"demo: dropped {dropped.name} into the inbox (surface {SURFACE})",
            "demo: q quits (and stops the demo's daemon and simulator)",
        ], exit_when_done=PART_NAME if exit_when_done else None)
        app.run()
        return 0 if app.return_code in (None, 0) else int(app.return_code)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        demo.stop()
        if demo.own_folder and demo.keep:
            print(f"camber demo: kept {demo.folder}", flush=True)
