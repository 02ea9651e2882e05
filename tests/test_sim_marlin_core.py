"""The Marlin core without a pty: bytes in, bytes out, the clock passed in (deterministic)."""

from __future__ import annotations

from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from camber.simulator.faults import Faults, parse_faults
from camber.simulator.marlin import MarlinConfig, MarlinCore, checksum, strip_line


def numbered(n: int, cmd: str) -> bytes:
    text = f"N{n} {cmd}"
    return f"{text}*{checksum(text)}\n".encode()


def run_until(core: MarlinCore, t: float) -> None:
    """Step through every deadline up to `t` (as the pty loop does)."""
    while True:
        deadline = core.next_deadline()
        if deadline is None or deadline > t:
            break
        core.step(deadline)
    core.step(t)


def make(**kw: Any) -> tuple[MarlinCore, list[dict[str, Any]]]:
    log: list[dict[str, Any]] = []
    faults = kw.pop("faults", None)
    core = MarlinCore(MarlinConfig(**kw), Faults(parse_faults(faults)) if faults else None,
                      log.append, now=0.0)
    core.boot(0.0)
    core.take_output()
    return core, log


def out(core: MarlinCore) -> list[str]:
    return core.take_output().decode("latin-1").splitlines()


def test_strip_line_and_checksum() -> None:
    assert strip_line("N12 G1 X1 Y2*99") == "G1 X1 Y2"
    assert strip_line("M105") == "M105"
    assert checksum("N-1 M110 N-1") == 125


def test_advanced_ok_reports_planner_and_buffer_space() -> None:
    core, _ = make(advanced_ok=True, time_scale=1.0)
    core.receive(numbered(1, "G1 X100 F6000"), 0.0)  # 1 s move
    assert out(core) == ["ok N1 P14 B3"]
    core.receive(b"M400\n", 0.1)  # waits for the move: no ok yet
    assert out(core) == []
    core.step(1.0)
    assert out(core) == ["ok P15 B3"]


def test_planner_full_holds_the_ok_until_a_block_ends() -> None:
    core, log = make(time_scale=1.0)
    for n in range(1, 16):
        core.receive(numbered(n, f"G1 X{n} F60"), 0.0)  # 1 mm at 1 mm/s: 1 s each
    assert out(core) == ["ok"] * 15
    core.receive(numbered(16, "G1 X16"), 0.0)
    assert out(core) == []  # 15 usable blocks, all taken
    assert core.next_deadline() == 1.0
    core.step(1.0)
    assert out(core) == ["ok"]
    assert [r["t"] for r in log][-1] == 1.0


def test_busy_keepalive_every_two_simulated_seconds_and_m113() -> None:
    core, _ = make(time_scale=0.5)
    core.receive(b"G4 S5\n", 0.0)  # 5 s simulated = 2.5 s real, busy every 1 s real
    for t in (0.5, 1.0, 1.5, 2.0, 2.5):
        core.step(t)
    assert out(core) == ["echo:busy: processing", "echo:busy: processing", "ok"]
    core.receive(b"M113 S0\nG4 S5\n", 3.0)
    core.step(6.0)
    assert out(core) == ["ok", "ok"]


def test_rx_ring_overflow_while_a_command_blocks() -> None:
    core, _ = make(time_scale=1.0, rx_buffer=128)
    core.receive(b"G4 S10\n", 0.0)
    lines = b"".join(numbered(n, "G1 X1.000000 Y1.000000") for n in range(1, 11))  # 10 x 29 B
    core.receive(lines, 0.1)
    assert core.stats.max_rx_fill == 128
    assert core.stats.rx_overflow_bytes == len(lines) - 128
    core.step(10.0)
    # Four whole lines were in the ring (4 x 29 B) and 12 bytes of the fifth.
    assert out(core) == ["ok"] * 5
    # The cut line runs into the next one sent: a checksum error and a resend of N5.
    core.receive(numbered(11, "G1 X2"), 10.1)
    assert out(core) == ["Error:checksum mismatch, Last Line: 4", "Resend: 5", "ok"]


def test_without_emergency_parser_m112_waits_its_turn() -> None:
    core, _ = make(time_scale=1.0, emergency_parser=False)
    core.receive(b"G4 S1\n", 0.0)
    core.receive(b"M112\n", 0.1)
    assert not core.halted  # still in the RX ring behind the dwell
    core.step(1.0)
    assert core.halted and out(core) == ["ok", "Error:Printer halted. kill() called!"]


def test_emergency_parser_acts_at_once_even_when_blocked() -> None:
    core, _ = make(time_scale=1.0)
    core.receive(b"M104 S210\nG4 S100\n", 0.0)
    core.receive(b"N5 M112*40\n", 0.1)  # the emergency parser skips N and ignores the checksum
    assert core.halted and core.hotend.target == 0
    assert out(core)[-1] == "Error:Printer halted. kill() called!"
    core.receive(b"M105\n", 0.2)
    assert out(core) == []


def test_m109_with_time_scale_zero_is_instant() -> None:
    core, _ = make(time_scale=0.0)
    core.receive(b"M190 S60\nM109 S200\nM105\n", 0.0)
    text = out(core)
    assert text[-1] == "ok T:200.00 /200.00 B:60.00 /60.00 @:20 B@:20"


def test_m109_waits_about_the_heating_time() -> None:
    core, _ = make(time_scale=1.0)
    core.receive(b"M109 S200\n", 0.0)
    t = 0.0
    while core.stats.oks == 0 and t < 300:
        t += 0.25
        core.step(t)
    assert 60 <= t <= 90  # tau 12 s to within 1 degree, then 10 s of residency
    reports = [x for x in out(core) if x.startswith(" T:")]
    assert reports[-1].endswith("W:0") or reports[-1].endswith("W:1")


def test_reset_at_reboots_and_loses_the_buffer() -> None:
    core, log = make(faults="reset-at=3")
    core.receive(numbered(1, "G1 X1") + numbered(2, "G1 X2") + numbered(3, "G1 X3"), 0.0)
    text = out(core)
    assert text[:2] == ["ok", "ok"] and "start" in text
    assert [r["cmd"] for r in log] == ["G1 X1", "G1 X2"]
    core.receive(numbered(1, "G1 X9"), 0.1)  # numbering starts over
    assert out(core) == ["ok"]


def test_g91_relative_and_m83_extrusion() -> None:
    core, log = make()
    core.receive(b"G1 X10 Y10 E1\nG91\nG1 X1 E0.5\nG90\nM83\nG1 X0 E0.25\nG92 E0\n", 0.0)
    assert [r["pos"][0] for r in log if r["cmd"].startswith("G1")] == [10.0, 11.0, 0.0]
    assert [r["e"] for r in log if r["cmd"].startswith("G1")] == [1.0, 1.5, 1.75]
    assert log[-1]["e"] == 0.0


def test_moves_are_clamped_to_the_workspace() -> None:
    core, log = make()
    core.receive(b"G1 X-5 Y300 Z10\n", 0.0)
    assert log[0]["pos"] == [0.0, 220.0, 10.0] and log[0]["clamped"] is True


def test_g28_takes_its_time_and_homes() -> None:
    core, log = make(time_scale=1.0)
    core.receive(b"G1 X50 Y60 Z5 F6000\nG28\n", 0.0)
    assert out(core) == ["ok"]  # G28 waits for the move, then homes for 4 simulated s
    run_until(core, 4.9)
    assert [x for x in out(core) if "busy" not in x] == []
    run_until(core, 5.0)
    assert [x for x in out(core) if "busy" not in x] == ["ok"]
    assert log[-1]["pos"] == [0.0, 0.0, 0.0]


def test_m108_ends_a_heating_wait() -> None:
    core, _ = make(time_scale=1.0, emergency_parser=True)
    core.receive(b"M109 S200\n", 0.0)
    core.step(1.0)
    core.receive(b"M108\n", 1.5)
    core.step(2.0)
    assert out(core)[-2:] == ["ok", "ok"] or out(core) == []
    assert core.stats.oks == 2


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), corrupt=st.floats(0.0, 0.03),
       chunk=st.integers(1, 4))
def test_a_correct_host_gets_every_line_once_in_order(seed: int, corrupt: float,
                                                      chunk: int) -> None:
    """Whatever the corruption, Marlin's numbering rules let a host that honours Resend and
    probes lost oks deliver each numbered line exactly once, in order."""
    log: list[dict[str, Any]] = []
    faults = Faults(parse_faults(f"corrupt={corrupt}"), seed=seed)
    core = MarlinCore(MarlinConfig(time_scale=0.0), faults, log.append, now=0.0)
    total, n, t = 60, 1, 0.0
    for _ in range(2000):
        if n > total:
            break
        batch = b"".join(numbered(k, f"G1 X{k}") for k in range(n, min(total, n + chunk - 1) + 1))
        t += 0.01
        core.receive(batch, t)
        text = core.take_output().decode("latin-1")
        clean = text.splitlines() == ["ok"] * len(text.splitlines())
        if clean and len(text.splitlines()) == min(chunk, total - n + 1):
            n += chunk
        else:
            # An error, a resend request or a garbled/lost ok: find out where the firmware is
            # (as a host would with a probe) and go on from the line after the last it took.
            n = core.last_n + 1
    numbers = [r["n"] for r in log if r["n"] is not None]
    assert numbers == list(range(1, len(numbers) + 1))
    if numbers[-1] != total:
        # Real Marlin runs a line whose N is damaged unchecked; for the last line of the job
        # nothing follows that would reveal it. It is in the log without a number.
        assert log[-1]["n"] is None


def test_four_line_command_buffer_then_the_ring() -> None:
    """The main loop reads up to 4 commands before running the first; B counts the free ones."""
    core, _ = make(advanced_ok=True, time_scale=1.0)
    core.receive(b"G4 S1\n" + numbered(1, "G1 X1") + numbered(2, "G1 X2") + numbered(3, "G1 X3")
                 + numbered(4, "G1 X4"), 0.0)
    assert len(core.cmdq) == 4 and bytes(core.rx) == numbered(4, "G1 X4")
    run_until(core, 1.0)
    assert out(core) == ["ok P15 B0", "ok N1 P14 B0", "ok N2 P13 B1", "ok N3 P12 B2",
                         "ok N4 P11 B3"]


def test_lower_case_gcode_and_unknown_text_without_n_and_checksum() -> None:
    core, log = make()
    core.receive(b"g1 x12 y3\n" + numbered(1, "M777 P1") + b"hello\n", 0.0)
    assert log[0]["pos"] == [12.0, 3.0, 0.0]
    assert out(core) == ["ok", 'echo:Unknown command: "M777 P1"', "ok",
                         'echo:Unknown command: "hello"', "ok"]
