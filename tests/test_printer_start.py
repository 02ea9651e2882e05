"""Requests that arrive while Printer.start_job is still reading the file (outside the lock)
are not lost: against `camber sim marlin` over a real pty (tests/simproc.py)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from simproc import sim_factory  # noqa: F401  (fixture)
from stream_jobs import write_job

from camber.host import profiles
from camber.host.printer import Printer, PrinterEvent

PROFILE = profiles.load("marlin-generic")
BIG = 300_000  # lines: the scan takes a while


def _start_in_thread(p: Printer, path: Path) -> tuple[threading.Thread, list[BaseException]]:
    errors: list[BaseException] = []

    def run() -> None:
        try:
            p.start_job(path, "big")
        except BaseException as err:  # reported by the test
            errors.append(err)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    deadline = time.monotonic() + 10
    while not getattr(p, "_starting", True) and t.is_alive() and time.monotonic() < deadline:
        time.sleep(0.0005)  # wait until start_job is reading the file (~0.1 s for BIG)
    return t, errors


def test_cancel_while_starting_cancels_the_job(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    job = write_job(tmp_path / "big.gcode", BIG)
    events: list[PrinterEvent] = []
    p = Printer(sim.port, PROFILE, on_event=events.append, reconnect_s=0.2)
    p.connect(timeout=10)
    try:
        n_before = len(sim.commands())
        t, errors = _start_in_thread(p, tmp_path / "big.gcode")
        p.cancel()
        t.join(60)
        assert not errors, errors
        out = p.wait_job(30)
        time.sleep(0.2)
        status = p.status()
    finally:
        p.disconnect()
    assert out.state == "cancelled", out
    ran = set(sim.commands()[n_before:]) & set(job[3:])
    assert len(ran) < 10, f"{len(ran)} job moves ran after the cancel"
    assert status.state == "idle"
    assert [e.data["state"] for e in events if e.kind == "job_done"] == ["cancelled"]


def test_pause_while_starting_starts_paused(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    write_job(tmp_path / "big.gcode", BIG)
    p = Printer(sim.port, PROFILE, reconnect_s=0.2)
    p.connect(timeout=10)
    try:
        t, errors = _start_in_thread(p, tmp_path / "big.gcode")
        p.pause()
        t.join(60)
        assert not errors, errors
        time.sleep(0.5)
        st = p.status()
        assert st.state == "paused", st.state
        assert st.job is not None and st.job["lines_sent"] < 10
        p.cancel()
        assert p.wait_job(30).state == "cancelled"
    finally:
        p.disconnect()
