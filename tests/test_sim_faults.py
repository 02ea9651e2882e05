"""Each fault of `camber sim --faults`, over the pty, plus the spec parser."""

from __future__ import annotations

import time

import pytest
import serial
from simproc import sim_factory
from test_sim_marlin_pty import Link, numbered

from camber.simulator.errors import SimulatorInputError
from camber.simulator.faults import Faults, parse_faults

__all__ = ["sim_factory"]


def test_parse_faults_spec() -> None:
    spec = parse_faults("corrupt=0.01,drop-ok=0.005,busy=0.1,resend-no-ok,reset-at=50,"
                        "disconnect-at=9")
    assert (spec.corrupt, spec.drop_ok, spec.busy) == (0.01, 0.005, 0.1)
    assert spec.resend_no_ok and spec.reset_at == 50 and spec.disconnect_at == 9
    assert parse_faults("drop-reply=0.1,garbage=0.2", "dobot").garbage == 0.2


@pytest.mark.parametrize("bad", ["corrupt=2", "bogus=1", "reset-at=x", "drop-ok",
                                 "reset-at=0", "resend-no-ok=3"])
def test_parse_faults_rejects(bad: str) -> None:
    with pytest.raises(SimulatorInputError):
        parse_faults(bad)


def test_dobot_only_fault_refused_for_marlin() -> None:
    with pytest.raises(SimulatorInputError, match="Dobot only"):
        parse_faults("garbage=0.1", "marlin")


def test_corruption_is_seeded_and_never_makes_line_ends() -> None:
    data = b"N1 G1 X1 Y2*33\n" * 200
    a = Faults(parse_faults("corrupt=0.05"), seed=3).corrupt(data, "in")
    b = Faults(parse_faults("corrupt=0.05"), seed=3).corrupt(data, "in")
    assert a == b and a != data
    assert a.count(b"\n") <= data.count(b"\n")
    changed = sum(x != y for x, y in zip(a, data, strict=True))
    assert 0.02 * len(data) < changed < 0.09 * len(data)


def _stream(link: Link, count: int, resend: bool = True) -> None:
    """A minimal correct host: one line at a time, honours Resend, ignores lost oks by M105."""
    n = 1
    while n <= count:
        link.send(numbered(n, f"G1 X{n % 200}"))
        want = n + 1
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            line = link.s.readline().decode("latin-1").strip()
            if line.startswith("Resend:"):
                want = int(line.split(":")[1])
            elif line == "ok":
                break
        n = want


def test_drop_ok_loses_oks(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "drop-ok=0.2", "--seed", "1"])
    link = Link(sim.port)
    link.s.timeout = 0.3
    oks = 0
    for n in range(1, 51):
        link.send(numbered(n, "G1 X1"))
        if link.s.readline() == b"ok\n":
            oks += 1
    summary = sim.stop()
    assert summary["faults"]["drop_ok"] == 50 - oks and 3 <= 50 - oks <= 20
    assert summary["commands"] == 50
    link.s.close()


def test_corrupt_both_directions_and_resend_recovery(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "corrupt=0.005", "--seed", "2"])
    link = Link(sim.port)
    link.s.timeout = 0.3
    _stream(link, 300)
    summary = sim.stop()
    assert summary["faults"].get("corrupt_in", 0) > 0
    assert summary["faults"].get("corrupt_out", 0) > 0
    assert sum(summary["errors"].values()) > 0
    moves = [r for r in sim.records() if r["n"] is not None]
    assert [r["n"] for r in moves] == list(range(1, len(moves) + 1))
    link.s.close()


def test_resend_fault_and_resend_no_ok(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "resend=0.3,resend-no-ok", "--seed", "4"])
    link = Link(sim.port)
    saw_resend_without_ok = False
    for n in range(1, 40):
        while True:
            link.send(numbered(n, "G1 X2"))
            first = link.s.readline().decode().strip()
            if first == "ok":
                break
            assert first.startswith("Error:checksum mismatch")
            assert link.s.readline().decode().strip() == f"Resend: {n}"
            link.s.timeout = 0.1
            saw_resend_without_ok |= link.s.readline() == b""
            link.s.timeout = 3
    assert saw_resend_without_ok
    assert [r["n"] for r in sim.records()] == list(range(1, 40))
    link.s.close()


def test_busy_storm(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "busy=0.3", "--seed", "5"])
    link = Link(sim.port)
    busy = 0
    for n in range(1, 31):
        link.send(numbered(n, "G1 X3"))
        lines = link.until("ok")
        busy += lines.count("echo:busy: processing")
    summary = sim.stop()
    assert busy >= summary["faults"]["busy_storm"] > 0
    link.s.close()


def test_reset_at(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "reset-at=5"])
    link = Link(sim.port)
    for n in range(1, 5):
        link.send(numbered(n, "G1 X1"))
        link.until("ok")
    link.send(numbered(5, "G1 X5"))
    assert link.until("echo: M92")[0] == "start"
    assert sim.stop()["commands"] == 4
    link.s.close()


def test_disconnect_at_and_port_returns(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--faults", "disconnect-at=3", "--reconnect-after", "0.3"])
    link = Link(sim.port)
    for n in range(1, 3):
        link.send(numbered(n, "G1 X1"))
        link.until("ok")
    link.send(numbered(3, "G1 X3"))
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            link.s.read(1)
    link.s.close()
    deadline = time.monotonic() + 5
    again = None
    while again is None and time.monotonic() < deadline:
        try:
            again = Link(sim.port)
        except (serial.SerialException, OSError, AssertionError):
            time.sleep(0.1)
    assert again is not None and again.banner[0] == "start"
    again.send(numbered(1, "G1 X9"))
    assert again.until("ok") == ["ok"]
    summary = sim.stop()
    assert summary["disconnects"] == 1 and summary["commands"] == 3
    again.s.close()
