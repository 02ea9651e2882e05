"""Printer events reach the listener in the order the state machine made them, although two
threads (the port's reader and the ticker) deliver them: against `camber sim marlin` over a real
pty (tests/simproc.py)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from simproc import sim_factory  # noqa: F401  (fixture)
from stream_jobs import write_job

from camber.host import profiles
from camber.host.printer import Printer, PrinterEvent

PROFILE = profiles.load("marlin-generic")


def test_nothing_stale_after_job_done_with_a_slow_listener(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    events: list[tuple[str, dict]] = []

    def listener(e: PrinterEvent) -> None:
        if e.kind == "progress" and threading.current_thread().name == "printer-tick":
            time.sleep(0.15)  # slow on the ticker's events: the reader thread goes on meanwhile
        events.append((e.kind, dict(e.data)))

    p = Printer(sim.port, PROFILE, on_event=listener, reconnect_s=0.2)
    p.connect(timeout=10)
    try:
        time.sleep(0.3)  # the connect's own events are delivered
        for k in range(1):
            write_job(tmp_path / "j.gcode", 3000 + 50 * k, seed=k)
            events.clear()
            p.start_job(tmp_path / "j.gcode", f"j{k}")
            assert p.wait_job(60).state == "done"
            time.sleep(0.7)
            kinds = [(kind, d.get("state")) for kind, d in events
                     if kind in ("state", "progress", "job_done")]
            done = kinds.index(("job_done", "done"))
            assert all(kind != "progress" and st != "printing" for kind, st in kinds[done:]), \
                kinds[done - 3:]
            states = [st for kind, st in kinds if kind == "state"]
            assert states[0] == "printing" and states[-1] == "idle", states
    finally:
        p.disconnect()
