"""The printer link against `camber sim marlin` over a real pty (tests/simproc.py): delivery,
faults, reset, disconnect, pause/resume, cancel, console, emergency stop."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from simproc import sim_factory  # noqa: F401  (fixture)
from stream_jobs import check_delivery, write_job

from camber.host import profiles
from camber.host.printer import Printer, PrinterEvent

PROFILE = profiles.load("marlin-generic")
FAULTS = "corrupt=0.01,drop-ok=0.005,busy=0.01,resend-no-ok"


def _printer(port: str, events: list[PrinterEvent] | None = None) -> Printer:
    p = Printer(port, PROFILE, on_event=(events.append if events is not None else None),
                reconnect_s=0.2)
    p.connect(timeout=10)
    return p


def test_clean_job_arrives_exactly(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    job = write_job(tmp_path / "j.gcode", 3000)
    events: list[PrinterEvent] = []
    p = _printer(sim.port, events)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        out = p.wait_job(60)
    finally:
        p.disconnect()
    assert out.state == "done", out.reason
    assert out.stats["lines"] == len(job) and out.stats["resends"] == 0
    executed = sim.commands()
    d = check_delivery(job, executed)
    assert d.complete and d.matched == len(job)
    assert (d.doubled, d.damaged, d.garbage, d.reordered) == (0, 0, 0, 0)
    kinds = {e.kind for e in events}
    assert {"state", "progress", "job_done"} <= kinds
    last = [e for e in events if e.kind == "progress"][-1].data
    assert last["layer_count"] == 6 and last["lines_total"] == len(job)


@pytest.mark.timeout(900)
def test_faulty_link_delivers_every_command_once_in_order(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    """corrupt 1% of bytes both ways, drop 0.5% of oks, busy storms, Resend without ok."""
    n = int(os.environ.get("CAMBER_FAULT_LINES", "100000"))  # the 100,000-line job
    sim = sim_factory("marlin", args=["--faults", FAULTS, "--seed", "11"])
    job = write_job(tmp_path / "big.gcode", n, seed=5)
    p = _printer(sim.port)
    t0 = time.monotonic()
    try:
        p.start_job(tmp_path / "big.gcode", "big")
        out = p.wait_job(900)
    finally:
        p.disconnect()
    elapsed = time.monotonic() - t0
    summary = sim.stop()
    assert out.state == "done", out.reason
    d = check_delivery(job, sim.records())
    report = (f"{n} lines in {elapsed:.0f} s: resends {out.stats['resends']}, "
              f"duplicate resends {out.stats['duplicate_resends']}, timeouts "
              f"{out.stats['timeouts']}; the firmware ran {d.damaged} job lines damaged "
              f"(flips the XOR checksum cannot see), {d.early} ahead of their turn and "
              f"{d.doubled} twice (N damaged: run unchecked, then resent) and {d.garbage} "
              f"other damaged lines unchecked; "
              f"faults {summary.get('faults')}")
    print(report)
    assert d.complete, f"lost {d.lost[:5]}, reordered {d.reordered}: {report}"
    assert out.stats["resends"] > 0 and out.stats["timeouts"] > 0  # the faults did happen
    assert d.matched + d.damaged == len(job)
    assert d.damaged < 0.03 * n and d.doubled + d.early < 0.01 * n, report


def test_reset_mid_job_fails_and_sends_only_heaters_off(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin", args=["--faults", "reset-at=400"])
    write_job(tmp_path / "j.gcode", 2000)
    p = _printer(sim.port)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        out = p.wait_job(30)
        time.sleep(0.3)
        status = p.status()
    finally:
        p.disconnect()
    assert out.state == "failed" and "reset" in out.reason
    recs = sim.records()
    boot = max(i for i, r in enumerate(recs) if r["cmd"].startswith("M110")) if recs else 0
    after = [r["cmd"] for r in recs[boot:]]
    assert not any(c.split()[0] in ("G0", "G1", "G28") for c in after), after
    assert status.state == "idle"  # handshaken again, usable


def test_disconnect_mid_job_fails_and_reconnects(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin", args=["--faults", "disconnect-at=300", "--reconnect-after",
                                      "0.5"])
    write_job(tmp_path / "j.gcode", 2000)
    p = _printer(sim.port)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        out = p.wait_job(30)
        assert out.state == "failed" and "port" in out.reason, out.reason
        deadline = time.monotonic() + 15
        while p.status().state != "idle" and time.monotonic() < deadline:
            time.sleep(0.1)
        assert p.status().state == "idle" and p.status().connected
    finally:
        p.disconnect()


def test_pause_resume_and_cancel(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin", baud=115200, time_scale=0.02)
    job = write_job(tmp_path / "j.gcode", 600)
    p = _printer(sim.port)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        sim.wait_for(lambda r: len(r) > 100, timeout=20)
        p.pause()
        time.sleep(0.5)
        n_paused = len(sim.records())
        time.sleep(0.5)
        assert len(sim.records()) == n_paused, "nothing runs while paused"
        assert p.status().state == "paused"
        p.resume()
        out = p.wait_job(60)
        assert out.state == "done", out.reason
        cmds = sim.commands()
        d = check_delivery(job, [c for c in cmds if not c.startswith(("G91", "G90 "))])
        lifts = [c for c in cmds if c.startswith("G1 Z") and "F600" in c]
        assert lifts[0].startswith("G1 Z5") and lifts[1].startswith("G1 Z-5"), lifts
        assert d.complete
        # cancel: heaters off, head lifted, outcome cancelled
        p.start_job(tmp_path / "j.gcode", "again")
        sim.wait_for(lambda r: len(r) > len(cmds) + 100, timeout=20)
        p.cancel()
        out2 = p.wait_job(30)
        assert out2.state == "cancelled"
        tail = sim.commands()[len(cmds):]
        assert "M104 S0" in tail and "M140 S0" in tail
        assert any(c.startswith("G1 Z") and "F600" in c for c in tail)
        assert len([c for c in tail if c.startswith("G1 X")]) < len(job) - 50
    finally:
        p.disconnect()


def test_pause_resume_keeps_relative_e(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    """The pause lift (G91 .. G90) must not leave E absolute: Marlin's G90 resets M83."""
    sim = sim_factory("marlin", baud=115200, time_scale=0.02)
    write_job(tmp_path / "j.gcode", 400)  # G90, M83: relative E
    p = _printer(sim.port)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        sim.wait_for(lambda r: len(r) > 100, timeout=20)
        p.pause()
        time.sleep(0.3)
        p.resume()
        out = p.wait_job(60)
    finally:
        p.disconnect()
    assert out.state == "done", out.reason
    recs = sim.records()
    lower = max(i for i, r in enumerate(recs) if r["cmd"].startswith("G1 Z-"))
    after = [(i, r) for i, r in enumerate(recs) if i > lower and " E" in r["cmd"]]
    assert len(after) > 100
    for i, r in after:
        de = float(r["cmd"].split(" E")[1].split()[0])
        assert r["e"] == pytest.approx(recs[i - 1]["e"] + de, abs=1e-4), (recs[i - 1], r)
    assert recs[-1]["e"] > recs[lower]["e"] + 1.0  # e kept growing after the resume


def test_console_and_emergency_stop(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    events: list[PrinterEvent] = []
    p = _printer(sim.port, events)
    try:
        p.send_console("M114")
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not any(
                e.kind == "console" and e.data["line"].startswith("X:") for e in events):
            time.sleep(0.02)
        assert any(e.kind == "console" and e.data["line"].startswith("X:") for e in events)
        p.emergency_stop()
        time.sleep(0.3)
        assert p.status().state == "error"
    finally:
        p.disconnect()
    assert sim.stop()["halted"] is True  # M112 reached the firmware's emergency parser


@pytest.mark.parametrize("flags", [["--advanced-ok"], ["--no-emergency-parser"]])
def test_dialect_variants(sim_factory, tmp_path: Path, flags: list[str]) -> None:  # noqa: F811
    sim = sim_factory("marlin", args=[*flags, "--faults", "corrupt=0.005,drop-ok=0.01",
                                      "--seed", "2"])
    job = write_job(tmp_path / "j.gcode", 3000)
    p = _printer(sim.port)
    try:
        p.start_job(tmp_path / "j.gcode", "j")
        out = p.wait_job(120)
    finally:
        p.disconnect()
    assert out.state == "done", out.reason
    d = check_delivery(job, sim.commands())
    assert d.complete and d.garbage + d.damaged + d.doubled < 60
