"""Marlin conformance of `camber sim marlin` over a real pty with pyserial."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial
from simproc import SimProc, sim_factory

from camber.simulator.marlin import checksum

__all__ = ["sim_factory"]


def numbered(n: int, cmd: str) -> bytes:
    """`N<n> <cmd>*<cs>` plus newline."""
    text = f"N{n} {cmd}"
    return f"{text}*{checksum(text)}\n".encode()


class Link:
    """A pyserial port on the simulator with line helpers."""

    def __init__(self, port: str) -> None:
        self.s = serial.Serial(port, 115200, timeout=3)
        self.banner = self.until("echo: M92")

    def until(self, prefix: str, timeout: float = 5.0) -> list[str]:
        """Lines up to and including the first starting with `prefix`."""
        out: list[str] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.s.readline().decode("latin-1").rstrip("\r\n")
            if line:
                out.append(line)
                if line.startswith(prefix):
                    return out
        raise AssertionError(f"no line starting with {prefix!r}; got {out}")

    def send(self, data: bytes) -> None:
        self.s.write(data)

    def quiet(self, seconds: float = 0.3) -> list[str]:
        """Whatever arrives within `seconds` (expected: nothing)."""
        self.s.timeout = seconds
        data = self.s.read(4096).decode("latin-1")
        self.s.timeout = 3
        return [x for x in data.splitlines() if x]


@pytest.fixture
def marlin(sim_factory) -> Iterator[tuple[SimProc, Link]]:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin")
    link = Link(sim.port)
    yield sim, link
    link.s.close()


def test_boot_banner_and_device_path(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    assert link.banner[0] == "start"
    assert any(x.startswith("echo:Marlin 2.1") for x in link.banner)
    assert sim.device.startswith("/dev/pts/")


def test_numbered_lines_ok_and_log(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(numbered(0, "M110 N0"))
    assert link.until("ok") == ["ok"]
    link.send(numbered(1, "G1 X10 Y20 Z0.3 E1.5 F1200"))
    assert link.until("ok") == ["ok"]
    link.send(numbered(2, "G1 X12").rstrip(b"\n") + b" ; a comment after the checksum\n")
    assert link.until("ok") == ["ok"]
    # A comment inside the numbered part takes the checksum with it (Marlin cuts at ';').
    link.send(numbered(3, "G1 X13 ; comment"))
    assert link.until("ok")[0] == "Error:No Checksum with line number, Last Line: 2"
    recs = sim.wait_for(lambda r: len(r) == 3)
    assert [r["cmd"] for r in recs] == ["M110 N0", "G1 X10 Y20 Z0.3 E1.5 F1200", "G1 X12"]
    assert recs[1]["pos"] == [10.0, 20.0, 0.3] and recs[1]["e"] == 1.5
    assert [r["i"] for r in recs] == [1, 2, 3] and recs[2]["n"] == 2


def test_duplicate_of_last_or_last_but_one_is_dropped_silently(
        marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    for n in (1, 2):
        link.send(numbered(n, f"G1 X{n}"))
        link.until("ok")
    link.send(numbered(2, "G1 X2") + numbered(1, "G1 X1"))
    assert link.quiet() == []
    link.send(numbered(3, "G1 X3"))
    assert link.until("ok") == ["ok"]
    assert sim.wait_for(lambda r: len(r) == 3)[-1]["cmd"] == "G1 X3"


@pytest.mark.parametrize(("line", "message"), [
    (numbered(5, "G1 X5"), "Error:Line Number is not Last Line Number+1, Last Line: 1"),
    (b"N2 G1 X5*99\n", "Error:checksum mismatch, Last Line: 1"),
    (b"N2 G1 X5\n", "Error:No Checksum with line number, Last Line: 1"),
])
def test_line_errors_request_resend_then_ok(marlin: tuple[SimProc, Link], line: bytes,
                                            message: str) -> None:
    sim, link = marlin
    link.send(numbered(1, "G1 X1"))
    link.until("ok")
    link.send(line)
    assert link.until("ok") == [message, "Resend: 2", "ok"]
    link.send(numbered(2, "G1 X2"))
    assert link.until("ok") == ["ok"]
    assert sim.wait_for(lambda r: len(r) == 2)[-1]["cmd"] == "G1 X2"


def test_line_error_flushes_what_was_sent_behind(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(b"N1 G1 X1*0\n" + numbered(2, "G1 X2") + numbered(3, "G1 X3"))
    assert link.until("ok") == ["Error:checksum mismatch, Last Line: 0", "Resend: 1", "ok"]
    assert link.quiet() == []
    assert sim.commands() == []
    assert sim.stop()["rx_flushed_bytes"] > 0


def test_printrun_m110_minus_one_and_unknown_command(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(b"N-1 M110 N-1*125\n")
    assert link.until("ok") == ["ok"]
    link.send(numbered(0, "M9999 X1"))
    assert link.until("ok") == ['echo:Unknown command: "M9999 X1"', "ok"]
    assert sim.wait_for(lambda r: len(r) == 2)[0]["cmd"] == "M110 N-1"


def test_empty_and_comment_lines_get_no_ok(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(b"\n; just a comment\n\r\n")
    assert link.quiet() == []
    assert sim.commands() == []


def test_unchecked_line_when_n_is_corrupted(marlin: tuple[SimProc, Link]) -> None:
    """Marlin checks only lines that start with N: a damaged N runs the line unchecked."""
    sim, link = marlin
    link.send(b"O1 G1 X4*77\n")
    out = link.until("ok")
    assert out[-1] == "ok" and out[0].startswith("echo:Unknown command")
    rec = sim.wait_for(lambda r: len(r) == 1)[0]
    assert rec["cmd"] == "O1 G1 X4" and rec["n"] is None


def test_line_longer_than_max_cmd_size_is_cut(marlin: tuple[SimProc, Link]) -> None:
    _, link = marlin
    long = numbered(1, "M117 " + "x" * 100)  # the checksum falls beyond 95 characters
    link.send(long)
    assert link.until("ok")[0] == "Error:No Checksum with line number, Last Line: 0"
    link.send(numbered(1, "M117 " + "y" * 80))  # 91 characters fit
    assert link.until("ok") == ["ok"]


def test_m105_m114_m115(marlin: tuple[SimProc, Link]) -> None:
    _, link = marlin
    link.send(b"M105\n")
    assert link.until("ok") == ["ok T:21.00 /0.00 B:21.00 /0.00 @:0 B@:0"]
    link.send(b"G92 X1 Y2 Z3 E4\nM114\n")
    assert link.until("ok") == ["ok"]
    assert link.until("ok") == ["X:1.00 Y:2.00 Z:3.00 E:4.00 Count X:80 Y:160 Z:1200", "ok"]
    link.send(b"M115\n")
    lines = link.until("ok")
    assert lines[0].startswith("FIRMWARE_NAME:Marlin 2.1")
    assert "Cap:EMERGENCY_PARSER:1" in lines and "Cap:AUTOREPORT_TEMP:1" in lines


def test_m110_sets_count_on_arrival_and_again_when_run(marlin: tuple[SimProc, Link]) -> None:
    _, link = marlin
    link.send(numbered(7, "M110 N10"))  # any N: M110 is not sequence-checked
    link.until("ok")
    link.send(numbered(11, "G1 X1"))
    assert link.until("ok") == ["ok"]
    # Unnumbered M110 queued behind numbered lines resets the count when it runs.
    link.send(b"M110 N0\n" + numbered(12, "G1 X2"))
    link.until("ok")
    link.until("ok")
    link.send(numbered(13, "G1 X3"))
    assert link.until("ok")[0] == "Error:Line Number is not Last Line Number+1, Last Line: 0"


def test_m112_halts_with_emergency_parser(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(b"M104 S200\nM112\n")
    lines = link.until("Error:Printer halted")
    assert lines[-1] == "Error:Printer halted. kill() called!"
    link.send(b"M105\n")
    assert link.quiet() == []
    summary = sim.stop()
    assert summary["halted"] is True


def test_busy_keepalive_during_long_dwell(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", time_scale=0.1)
    link = Link(sim.port)
    link.send(b"M113 S1\nG4 S5\n")  # 5 simulated s = 0.5 s here, busy every 0.1 s
    link.until("ok")
    lines = link.until("ok", timeout=5)
    busy = [x for x in lines if x == "echo:busy: processing"]
    assert 2 <= len(busy) <= 6, lines  # about 4; loose: the machine is shared
    link.s.close()


def test_m109_waits_with_temperature_reports(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", time_scale=0.02)
    link = Link(sim.port)
    link.send(b"M109 S200\n")
    lines = link.until("ok", timeout=10)
    reports = [x for x in lines if x.startswith(" T:")]
    assert len(reports) >= 20  # about 70 simulated seconds, one a second
    assert reports[0].endswith("W:?") and "/200.00" in reports[0]
    link.send(b"M105\n")
    temp = float(link.until("ok")[0].split("T:")[1].split()[0])
    assert abs(temp - 200.0) < 1.5
    link.s.close()


def test_m155_auto_report(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", time_scale=0.1)
    link = Link(sim.port)
    link.send(b"M155 S1\n")
    link.until("ok")
    got = [x for x in link.quiet(0.5) if x.startswith(" T:")]
    assert 2 <= len(got) <= 8  # about 5
    link.s.close()


def test_planner_paces_oks_with_move_time(sim_factory) -> None:  # type: ignore[no-untyped-def]
    """20 moves of 10 mm at 6000 mm/min take 2 simulated s: the last oks wait for the planner."""
    sim = sim_factory("marlin", time_scale=0.5, args=["--advanced-ok"])
    link = Link(sim.port)
    t0 = time.monotonic()
    oks = []
    for k in range(20):
        link.send(numbered(k + 1, f"G1 X{10 * (k % 2 + 1)} F6000"))
        oks.append(link.until("ok")[-1])
    elapsed = time.monotonic() - t0
    assert oks[0] == "ok N1 P14 B3"
    # 15 usable blocks: the 16th move waits for the first (0.1 s x 0.5 = 0.05 s each)
    assert any(x.startswith("ok N16 P0") or x.startswith("ok N16 P1") for x in oks)
    assert 0.2 <= elapsed < 3.0
    link.s.close()


def test_rx_overflow_loses_bytes(sim_factory) -> None:  # type: ignore[no-untyped-def]
    """A host that sends far ahead while a dwell blocks the main loop overflows 128 bytes."""
    sim = sim_factory("marlin", time_scale=0.2)
    link = Link(sim.port)
    burst = b"G4 S1\n" + b"".join(numbered(k, f"G1 X{k}.0000 Y1.0000") for k in range(1, 21))
    link.send(burst)
    time.sleep(0.6)
    link.quiet(0.3)
    summary = sim.stop()
    assert summary["rx_overflow_bytes"] > 0
    assert summary["max_rx_fill"] == 128
    link.s.close()


def test_baud_pacing(sim_factory) -> None:  # type: ignore[no-untyped-def]
    """At 9600 baud (960 bytes/s) M115's ~1 kB reply takes about a second."""
    sim = sim_factory("marlin", baud=9600)
    link = Link(sim.port)
    t0 = time.monotonic()
    link.send(b"M115\n")
    lines = link.until("ok", timeout=10)
    elapsed = time.monotonic() - t0
    size = sum(len(x) + 1 for x in lines)
    assert elapsed >= 0.8 * size / 960.0
    link.s.close()


def test_latency_delays_replies(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", args=["--latency-ms", "100"])
    link = Link(sim.port)
    t0 = time.monotonic()
    link.send(b"M105\n")
    link.until("ok")
    assert time.monotonic() - t0 >= 0.09
    link.s.close()


def test_reopen_resets_the_board(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(numbered(1, "G1 X1"))
    link.until("ok")
    link.s.close()
    time.sleep(0.2)  # a reopen within a few ms of the close is not seen as one
    again = Link(sim.port)
    assert again.banner[0] == "start"
    again.send(numbered(1, "G1 X2"))  # numbering starts over after the reset
    assert again.until("ok") == ["ok"]
    again.s.close()


def test_sigterm_writes_summary(marlin: tuple[SimProc, Link]) -> None:
    sim, link = marlin
    link.send(numbered(1, "G1 X1"))
    link.until("ok")
    summary = sim.stop()
    assert summary["commands"] == 1 and summary["firmware"] == "marlin"
    last = sim.log_path.read_text().splitlines()[-1]
    assert last.startswith('{"summary"')
    assert not (sim.log_path.parent / "ttySIM0").exists()  # the symlink is removed


def test_m112_without_emergency_parser_waits_behind_a_dwell(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("marlin", time_scale=0.1, args=["--no-emergency-parser"])
    link = Link(sim.port)
    link.send(b"M115\n")
    assert "Cap:EMERGENCY_PARSER:0" in link.until("ok")
    t0 = time.monotonic()
    link.send(b"G4 S3\n")  # 0.3 s of dwell: the main loop stops reading
    time.sleep(0.05)
    link.send(b"M112\n")  # waits in the RX ring until the dwell ends
    lines = link.until("Error:Printer halted", timeout=5)
    assert time.monotonic() - t0 >= 0.25
    assert next(x for x in lines if "busy" not in x) == "ok"  # the dwell ended before the kill
    link.s.close()
