"""Start `camber sim` as a subprocess for tests: `with SimProc("marlin", tmp_path) as sim: ...`.

`sim.port` is the path to open (the symlink), `sim.log_path` the JSONL log, `sim.commands()` the
executed commands in order, `sim.records()` their dicts, `sim.stop()` sends SIGTERM, waits and
returns the summary dict. Defaults: `--baud 0 --time-scale 0` (unpaced, instant); pass extra
flags in `args`. The `sim_factory` fixture (import it into a test module or conftest) starts
any number of simulators and stops them all at the end of the test.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0


class SimProc:
    """One running `camber sim` subprocess."""

    def __init__(self, firmware: str, tmp: Path, args: Sequence[str] = (),
                 baud: int = 0, time_scale: float = 0.0, name: str = "ttySIM") -> None:
        self.firmware = firmware
        self.port = str(tmp / name)
        self.log_path = tmp / f"{name}.jsonl"
        cmd = [sys.executable, "-m", "camber.host.cli", "sim", firmware, "--link", self.port,
               "--log", str(self.log_path), "--baud", str(baud),
               "--time-scale", str(time_scale), *args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.stderr_path = tmp / f"{name}.stderr"
        self._stderr = self.stderr_path.open("w")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._stderr,
                                     text=True, env=env)
        self.summary: dict[str, Any] | None = None
        self.device = self._first_line()

    def _first_line(self) -> str:
        assert self.proc.stdout is not None
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if sel.select(timeout=0.2):
                line = self.proc.stdout.readline().strip()
                if line:
                    sel.close()
                    return line
                break  # EOF: it exited
            if self.proc.poll() is not None:
                break
        sel.close()
        self.kill()
        raise RuntimeError(f"camber sim did not start: {self.stderr_text()}")

    def stderr_text(self) -> str:
        """What the simulator wrote to stderr so far."""
        if not self._stderr.closed:
            self._stderr.flush()
        return self.stderr_path.read_text(errors="replace")

    def records(self) -> list[dict[str, Any]]:
        """The executed-command records of the log so far (the summary excluded)."""
        if not self.log_path.exists():
            return []
        out = []
        for line in self.log_path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line being written
            if "summary" not in rec:
                out.append(rec)
        return out

    def commands(self) -> list[str]:
        """The executed commands (without N and checksum), in execution order."""
        return [r["cmd"] for r in self.records()]

    def wait_for(self, pred: Callable[[list[dict[str, Any]]], bool],
                 timeout: float = 10.0) -> list[dict[str, Any]]:
        """Poll the log until `pred(records)` holds; returns the records (AssertionError if not)."""
        deadline = time.monotonic() + timeout
        while True:
            recs = self.records()
            if pred(recs):
                return recs
            if time.monotonic() > deadline:
                raise AssertionError(f"log condition not met in {timeout} s; last "
                                     f"{[r.get('cmd') for r in recs[-5:]]}")
            time.sleep(0.02)

    def stop(self) -> dict[str, Any]:
        """SIGTERM, wait, and return the summary dict (from the last stdout line)."""
        if self.summary is not None:
            return self.summary
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, _ = self.proc.communicate(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        self._stderr.close()
        summary: dict[str, Any] = {}
        for line in reversed(out.splitlines()):
            if line.startswith("{"):
                summary = json.loads(line).get("summary", {})
                break
        self.summary = summary
        return summary

    def kill(self) -> None:
        """Kill at once (used on failures)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=STOP_TIMEOUT_S)
        if not self._stderr.closed:
            self._stderr.close()

    def __enter__(self) -> SimProc:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        except Exception:
            self.kill()


@pytest.fixture
def sim_factory(tmp_path: Path) -> Iterator[Callable[..., SimProc]]:
    """`sim_factory("marlin", args=[...], baud=0, time_scale=0)` -> a started SimProc."""
    started: list[SimProc] = []

    def make(firmware: str = "marlin", args: Sequence[str] = (), baud: int = 0,
             time_scale: float = 0.0) -> SimProc:
        sim = SimProc(firmware, tmp_path, args, baud=baud, time_scale=time_scale,
                      name=f"ttySIM{len(started)}")
        started.append(sim)
        return sim

    yield make
    for sim in started:
        try:
            sim.stop()
        except Exception:
            sim.kill()
