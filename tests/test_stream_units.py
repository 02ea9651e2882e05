"""The sans-I/O pieces of the link: window, history, job reader, move tracker, and the streamer
driven line by line with a scripted firmware (no port, no clock: times are passed in)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from camber.host.errors import CamberError
from camber.host.history import History, Sent
from camber.host.jobfile import JobFile, Progress, scan
from camber.host.moves import Tracker
from camber.host.protocol import marlin as mp
from camber.host.streamer import MarlinStreamer, StreamOptions
from camber.host.window import Entry, Window


@given(st.lists(st.tuples(st.integers(5, 60), st.booleans()), max_size=40),
       st.lists(st.sampled_from(["plain", "probe"]), max_size=60))
def test_window_never_counts_more_free_than_true(sent: list[tuple[int, bool]],
                                                 acks: list[str]) -> None:
    """However oks are lost, matching only under-estimates free space (or is exact)."""
    w = Window(10_000)
    for i, (size, probe) in enumerate(sent):
        w.push(Entry(None if probe else i, size, 0.0, "M105" if probe else "G1"))
    before = len(w)
    retired = 0
    for a in acks:
        retired += len(w.ack_plain() if a == "plain" else w.ack_probe())
    assert retired <= before and len(w) == before - retired
    assert w.nbytes == sum(e.nbytes for e in w.entries)
    assert w.probes() == sum(e.probe for e in w.entries)
    if w.entries:
        w.remove(w.entries[-1])
    w.drop_from(len(sent) // 2)
    assert w.probes() == sum(e.probe for e in w.entries)


def test_window_ack_number_and_drop() -> None:
    w = Window(100)
    for n in range(1, 6):
        w.push(Entry(n, 10, 0.0, "G1"))
    assert [e.n for e in w.ack_number(3)] == [1, 2, 3]
    assert [e.n for e in w.drop_from(5)] == [5] and [e.n for e in w.entries] == [4]
    assert w.fits(90) and not w.fits(91)


def test_history_bounded() -> None:
    h = History(3)
    for n in range(10):
        h.add(n, Sent(f"G1 X{n}", n))
    assert h.get(6) is None and h.get(9) == Sent("G1 X9", 9)


def test_jobfile_lazy_constant_memory(tmp_path: Path) -> None:
    path = tmp_path / "big.gcode"
    with path.open("w") as f:
        f.write(";TIME:1000\n;LAYER_COUNT:10\n")
        for i in range(1_000_000):
            if i % 100_000 == 0:
                f.write(f";LAYER:{i // 100_000}\n")
            f.write("G1 X1.5 Y2.5 E0.01 ; c\n")
    tracemalloc.start()
    job = JobFile(path)
    count = 0
    last = None
    for line in job.commands():
        count += 1
        last = line
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert count == job.info.commands == 1_000_000
    assert job.info.layer_count == 10 and job.info.estimated_s == 1000
    assert last is not None and last.layer == 9 and last.command == "G1 X1.5 Y2.5 E0.01"
    assert peak < 5_000_000, peak  # bytes: nothing proportional to the file


def test_jobfile_refuses_unsendable(tmp_path: Path) -> None:
    p = tmp_path / "x.gcode"
    p.write_text("G1 X1\nM117 " + "y" * 100 + "\n")
    with pytest.raises(CamberError, match="line 2"):
        scan(p)
    with pytest.raises(CamberError, match="no such file"):
        scan(tmp_path / "none.gcode")


def test_progress_time_left() -> None:
    pr = Progress(1000, estimated_s=100.0)
    assert pr.remaining_s(0, 0.0) == 100.0
    assert pr.remaining_s(500, 100.0) == pytest.approx(100.0)  # pace: twice the estimate
    assert pr.remaining_s(1000, 5.0) == 0.0 and Progress(10, None).remaining_s(0, 0) is None


def test_tracker_lift_lower_keeps_mode_and_feed() -> None:
    t = Tracker()
    for c in ("G90", "G1 X10 Y10 Z248 F3000", "G1 X11 E0.5"):
        t.feed_line(c)
    assert t.lift(5, 250, 600) == ["G91", "G1 Z2 F600", "G90"]  # only 2 mm below the top
    assert t.lift(5, 250, 600) == []
    assert t.lower(600) == ["G91", "G1 Z-2 F600", "G90", "G1 F3000"]
    assert t.filament_mm == pytest.approx(0.5)


def test_tracker_lift_lower_restores_relative_e() -> None:
    """Marlin's G90 makes E absolute again: a job in M83 gets its M83 back after the lift."""
    t = Tracker()
    for c in ("G90", "M83", "G1 X10 Y10 Z10 F3000", "G1 X11 E0.5"):
        t.feed_line(c)
    assert t.lift(5, 250, 600) == ["G91", "G1 Z5 F600", "G90", "M83"]
    assert t.lower(600) == ["G91", "G1 Z-5 F600", "G90", "M83", "G1 F3000"]
    t.feed_line("G91")  # relative XYZ: no mode change at all
    assert t.lift(5, 250, 600) == ["G1 Z5 F600"]


# ---------------------------------------------------------------------------------------------
# the streamer, scripted


def _ready(opts: StreamOptions | None = None) -> MarlinStreamer:
    s = MarlinStreamer(opts or StreamOptions())
    s.connected(0.0)
    assert s.take_output() == b"\n" + mp.encode_numbered(0, "M110 N0")
    s.receive("ok", 0.01)
    assert s.take_output() == mp.encode_numbered(1, "M115")
    s.receive("FIRMWARE_NAME:Marlin 2.1.2", 0.02)
    s.receive("Cap:AUTOREPORT_TEMP:1", 0.02)
    s.receive("ok", 0.02)
    assert s.state == "idle"
    assert s.take_output() == mp.encode_numbered(2, "M155 S2")
    s.receive("ok", 0.03)
    return s


def _job(s: MarlinStreamer, cmds: list[str], now: float = 0.1) -> None:
    from camber.host.jobfile import JobLine

    lines = iter([JobLine(i, i + 1, c, -1) for i, c in enumerate(cmds)])
    s.start_job("t", lines, Progress(len(cmds), None), 0, now)


def _sent(data: bytes) -> list[tuple[int, str] | str]:
    out: list[tuple[int, str] | str] = []
    for raw in data.split(b"\n"):
        if raw:
            d = mp.decode_numbered(raw + b"\n")
            out.append(d if d is not None else raw.decode())
    return out


def test_window_counts_bytes_and_one_line_option() -> None:
    s = _ready()
    cmds = [f"G1 X{i}.123 Y{i}.456 E0.01234" for i in range(20)]
    _job(s, cmds)
    first = s.take_output()
    assert len(first) <= 127 and len(_sent(first)) == len(first) // len(
        mp.encode_numbered(3, cmds[0]))
    s1 = _ready(StreamOptions(one_line_at_a_time=True))
    _job(s1, cmds)
    assert len(_sent(s1.take_output())) == 1


def test_duplicate_resends_for_one_fault_are_handled_once_with_or_without_ok() -> None:
    for with_ok in (True, False):
        s = _ready()
        cmds = [f"G1 X{i}" for i in range(30)]
        _job(s, cmds)
        sent = _sent(s.take_output())
        first_n = sent[0][0]  # type: ignore[index]
        # line first_n+1 damaged; the lines behind it produce echoes of the same fault
        s.receive("ok", 0.2)
        s.take_output()  # the ok made room for one more line
        for _ in range(3):
            s.receive(f"Error:checksum mismatch, Last Line: {first_n}", 0.2)
            s.receive(f"Resend: {first_n + 1}", 0.2)
            if with_ok:
                s.receive("ok", 0.2)
        probes = s.take_output()
        assert probes == b"M105\nM105\n"  # one resync, nothing else behind the probes
        assert s.counters["resends"] == 1
        s.receive("ok T:20.0 /0.0 B:20.0 /0.0", 0.21)
        again = _sent(s.take_output())
        assert again[0] == (first_n + 1, f"G1 X{first_n + 1 - 3}")


def test_lost_ok_probe_and_no_doubling() -> None:
    s = _ready()
    cmds = [f"G1 X{i}" for i in range(4)]
    _job(s, cmds)
    sent = _sent(s.take_output())
    assert [c for _, c in sent] == [*cmds, "M105"]  # type: ignore[misc]  # the closing fence
    for _ in range(3):
        s.receive("ok", 0.11)  # the fourth ok is lost, and the fence's answer too
    s.tick(0.2)
    s.tick(0.3)
    probe = _sent(s.take_output())
    assert probe and probe[0][1] == "M105"  # type: ignore[index]  # a numbered status query
    assert s.job is not None and s.job.final is None
    s.receive("ok T:20.0 /0.0 B:20.0 /0.0", 0.31)  # settles the lost oks: job done
    assert s.job.final == "done"
    assert s.counters["timeouts"] >= 1 and "lines_resent" not in s.counters


def test_last_progress_comes_before_job_done_and_none_after() -> None:
    s = _ready()
    cmds = [f"G1 X{i}" for i in range(4)]
    _job(s, cmds)
    s.take_output()
    for _ in range(4):
        s.receive("ok", 0.11)
    s.receive("ok T:20.0 /0.0 B:20.0 /0.0", 0.12)  # the fence: done
    kinds = [(k, d) for k, d in s.take_events() if k in ("progress", "job_done")]
    assert [k for k, _ in kinds[-2:]] == ["progress", "job_done"]
    assert kinds[-2][1]["lines_sent"] == 4 and kinds[-2][1]["progress"] == 1.0
    s.tick(1.0)
    s.tick(2.0)
    assert not [k for k, _ in s.take_events() if k == "progress"]  # stale after job_done


def test_nothing_numbered_behind_unacknowledged_m110() -> None:
    s = _ready()
    _job(s, ["G1 X1", "M110 N5", "G1 X2", "G1 X3"])
    sent = _sent(s.take_output())
    assert [c for _, c in sent] == ["G1 X1", "M110 N4"]  # type: ignore[misc]
    s.receive("ok", 0.2)
    assert _sent(s.take_output()) == []
    s.receive("ok", 0.2)
    assert [c for _, c in _sent(s.take_output())] == ["G1 X2", "G1 X3", "M105"]  # type: ignore[misc]


def test_reset_and_fatal_fail_job_and_send_only_heaters_off() -> None:
    for line, word in (("start", "reset"), ("Error:Printer halted. kill() called!", "halted")):
        s = _ready()
        _job(s, [f"G1 X{i}" for i in range(50)])
        s.take_output()
        s.receive(line, 0.3)
        out = s.take_output()
        assert out.startswith(b"M104 S0\nM140 S0\n")
        assert b"G1" not in out and b"G28" not in out
        assert s.job is not None and s.job.final == "failed" and word in s.job.reason


def test_numbering_and_silence_failures_send_heaters_off_and_lift_unnumbered() -> None:
    """A failure of numbering (or a silent printer) cannot rely on numbered lines: the heaters
    go off and the head is lifted with unnumbered commands, at once."""
    safe = ["M104 S0", "M140 S0", "G91", "G1 Z5 F600", "G90", "M83"]
    # the firmware keeps asking for a line the host never sent
    s = _ready()
    _job(s, ["G90", "M83", "G1 X1 Y1 Z1 F1200"] + [f"G1 X{i} E0.1" for i in range(50)])
    s.take_output()
    for _ in range(5):
        s.receive("Resend: 9999", 0.3)
    assert s.job is not None and s.job.final == "failed" and "9999" in s.job.reason
    assert _sent(s.take_output())[:len(safe)] == safe  # strings: no N, no checksum
    s.tick(0.4)
    s.receive("ok", 0.41)
    assert not any(isinstance(x, tuple) and x[1] in safe for x in _sent(s.take_output()))
    # the printer stops answering
    s = _ready()
    _job(s, ["G90", "M83", "G1 X1 Y1 Z1 F1200"] + [f"G1 X{i} E0.1" for i in range(50)])
    s.take_output()
    s.tick(60.0)
    assert s.job is not None and s.job.final == "failed" and "not responding" in s.job.reason
    out = [x for x in _sent(s.take_output()) if x != "M105" and not (
        isinstance(x, tuple) and x[1] == "M105")]  # the probes before giving up
    assert out[:len(safe)] == safe
    # the resend is no longer in the history
    s = _ready(StreamOptions(history_size=4))
    _job(s, [f"G1 X{i}" for i in range(50)])
    first = _sent(s.take_output())
    s.history.clear()  # (the history's bound passed by)
    n0 = first[1][0]  # type: ignore[index]
    s.resync = n0
    s._end_resync()
    s._pump(0.3)
    assert s.job.final == "failed" and "no longer in the history" in s.job.reason
    assert _sent(s.take_output())[:5] == ["M104 S0", "M140 S0", "G91", "G1 Z5 F600", "G90"]


def test_polls_m105_without_autoreport_and_interleaves_console() -> None:
    s = MarlinStreamer(StreamOptions(temp_interval=2.0))
    s.connected(0.0)
    s.take_output()
    s.receive("ok", 0.01)
    s.take_output()
    s.receive("ok", 0.02)  # M115 answered, no AUTOREPORT_TEMP capability
    assert s.state == "idle" and s.take_output() == b""
    s.tick(3.0)
    assert [c for _, c in _sent(s.take_output())] == ["M105"]  # type: ignore[misc]
    s.receive("ok T:25.0 /0.0 B:24.0 /0.0 @:0 B@:0", 3.01)
    assert s.temps["hotend"] == (25.0, 0.0)
    _job(s, [f"G1 X{i}.5 Y{i}.5" for i in range(40)], now=3.1)
    s.take_output()
    s.console("M114 ; where", 3.1)
    s.receive("ok", 3.11)  # frees room: the console line goes first, then the job goes on
    nxt = _sent(s.take_output())
    assert nxt[0][1] == "M114"  # type: ignore[index]
    events = s.take_events()
    s.receive("X:1.50 Y:1.50 Z:0.00 E:0.00 Count X:120 Y:120 Z:0", 3.12)
    assert any(k == "console" and d["line"].startswith("X:") for k, d in s.take_events())
    assert s.position[:2] == [1.5, 1.5] and events is not None
