"""The Dobot stock-firmware link: frame codec (hypothesis), translation, and a non-planar job
against `camber sim dobot` with lost replies, garbage and corruption."""

from __future__ import annotations

import math
import re
import struct
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from simproc import sim_factory  # noqa: F401  (fixture)

from camber.host import profiles
from camber.host.dobot_link import check, translate
from camber.host.errors import CamberError
from camber.host.printer import Printer
from camber.host.protocol import dobot as dp

PROFILE = profiles.load("dobot-magician-native")


def test_frame_examples_from_design() -> None:
    assert dp.get_pose() == bytes.fromhex("AAAA020A00F6")
    assert dp.queue_control(dp.QUEUE_START) == bytes.fromhex("AAAA02F0010F")


@given(st.integers(0, 255), st.integers(0, 3), st.binary(max_size=60),
       st.binary(max_size=20), st.lists(st.integers(1, 9), min_size=1, max_size=8))
def test_decoder_roundtrip_through_garbage_and_any_chunking(
        cmd_id: int, ctrl: int, params: bytes, garbage: bytes, cuts: list[int]) -> None:
    data = garbage.replace(b"\xaa", b"\x00") + dp.encode(cmd_id, ctrl, params)
    dec = dp.FrameDecoder()
    frames: list[dp.Frame] = []
    pos, k = 0, 0
    while pos < len(data):
        frames += dec.feed(data[pos:pos + cuts[k % len(cuts)]])
        pos += cuts[k % len(cuts)]
        k += 1
    assert frames == [dp.Frame(cmd_id, ctrl, params)]


@given(st.binary(min_size=1, max_size=30), st.integers(0, 200), st.integers(1, 255))
def test_decoder_drops_damaged_frames(params: bytes, pos: int, flip: int) -> None:
    raw = bytearray(dp.encode(dp.CP_CMD, 3, params))
    i = 3 + pos % (len(raw) - 3)  # damage length, payload or checksum
    raw[i] ^= flip
    # a damaged length can hold the decoder until that many bytes came: more frames follow
    got = dp.FrameDecoder().feed(bytes(raw) + dp.get_pose() * 40)
    assert got[-1] == dp.Frame(dp.GET_POSE, 0, b"")
    assert dp.Frame(dp.CP_CMD, 3, params) not in got


def _job(path: Path, n: int) -> list[tuple[float, float, float]]:
    pts = []
    with path.open("w") as f:
        f.write(";LAYER_COUNT:1\nG28\nG90\nM83\nM104 S200\nG92 E0\n")
        for i in range(n):
            a = i * 0.05
            p = (200 + 30 * math.cos(a), 30 * math.sin(a), -59 + 0.001 * i + math.sin(a) ** 2)
            f.write(f"G1 X{p[0]:.3f} Y{p[1]:.3f} Z{p[2]:.3f} E0.02 F1200\n")
            pts.append(p)
        f.write("G1 E-1 F1800\nG0 X200 Y0 Z-20 F3000\nG4 P50\n")
    pts.append((200.0, 0.0, -20.0))
    return pts


def test_translation_and_refusal_before_start(tmp_path: Path) -> None:
    _job(tmp_path / "j.gcode", 10)
    ops = list(translate(tmp_path / "j.gcode", PROFILE))
    labels = [o.label.split()[0] for o in ops]
    assert labels[0] == "SetHOMECmd" and labels.count("SetCPCmd") == 10
    assert "SetEMotorS" in labels and "SetPTPCmd" in labels and labels[-1] == "SetWAITCmd"
    cp = next(o for o in ops if o.label.startswith("SetCPCmd"))
    mode, x, _y, _z, v = struct.unpack("<Bffff", cp.frame[5:-1])
    assert mode == 1 and v == pytest.approx(20.0) and x == pytest.approx(230.0, abs=1e-3)
    total, n_ops, skipped = check(tmp_path / "j.gcode", PROFILE)
    assert skipped == {"M104": 1} and n_ops == len(ops) and total == 18
    bad = tmp_path / "arc.gcode"
    bad.write_text("G28\n" + "G1 X200 Y0 Z0 F600\n" * 5 + "G2 X210 Y0 I5 J0\n")
    with pytest.raises(CamberError, match=r"line 7.*G2 cannot be expressed"):
        check(bad, PROFILE)


def test_nonplanar_job_every_move_once_in_order(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("dobot", args=["--faults", "drop-reply=0.02,garbage=0.02,corrupt=0.002",
                                     "--seed", "4", "--queue-depth", "16"])
    pts = _job(tmp_path / "np.gcode", 1500)
    p = Printer(sim.port, PROFILE)
    p.connect(timeout=10)
    try:
        p.start_job(tmp_path / "np.gcode", "np")
        out = p.wait_job(120)
    finally:
        p.disconnect()
    summary = sim.stop()
    assert out.state == "done", out.reason
    assert out.stats["lost_replies"] > 0  # the faults did happen
    moves = []
    for r in sim.records():
        m = re.match(r"Set(?:CP|PTP)Cmd mode=\d x=(\S+) y=(\S+) z=(\S+)", r["cmd"])
        if m:
            moves.append(tuple(float(v) for v in m.groups()))
    assert len(moves) == len(pts)
    for got, want in zip(moves, pts, strict=True):
        assert got == pytest.approx(want, abs=2e-3)
    assert summary["queue_overflows"] == 0 and summary["alarms"] == []


def test_alarm_fails_job_with_its_meaning(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("dobot", time_scale=0.05)
    g = tmp_path / "far.gcode"
    g.write_text("G28\n" + "".join(f"G1 X{200 + i} Y0 Z-50 F1200\n" for i in range(20))
                 + "G1 X600 Y0 Z0 F1200\n" + "G1 X200 Y0 Z-50 F1200\n" * 20)
    p = Printer(sim.port, PROFILE)
    p.connect(timeout=10)
    try:
        p.start_job(g, "far")
        out = p.wait_job(60)
    finally:
        p.disconnect()
    assert out.state == "failed" and "alarm" in out.reason and "reach" in out.reason, out.reason


def test_pause_resume_cancel(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("dobot", time_scale=0.2)
    _job(tmp_path / "np.gcode", 400)
    p = Printer(sim.port, PROFILE)
    p.connect(timeout=10)
    try:
        p.start_job(tmp_path / "np.gcode", "np")
        sim.wait_for(lambda r: len(r) > 20, timeout=20)
        p.pause()
        time.sleep(0.6)
        n = len(sim.records())
        time.sleep(0.6)
        assert len(sim.records()) == n and p.status().state == "paused"
        p.resume()
        sim.wait_for(lambda r: len(r) > n + 10, timeout=20)
        p.cancel()
        out = p.wait_job(10)
        assert out.state == "cancelled"
        time.sleep(0.5)
        n_after = len(sim.records())
        time.sleep(0.5)
        assert len(sim.records()) == n_after < 400  # the queue was stopped
    finally:
        p.disconnect()


def test_cancel_while_starting_runs_nothing(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    """A cancel that arrives while start_job translates the file is not lost."""
    import threading

    sim = sim_factory("dobot", time_scale=0.2)
    _job(tmp_path / "np.gcode", 20_000)
    p = Printer(sim.port, PROFILE)
    p.connect(timeout=10)
    try:
        n0 = len(sim.records())
        t = threading.Thread(target=p.start_job, args=(tmp_path / "np.gcode", "np"), daemon=True)
        t.start()
        deadline = time.monotonic() + 10
        while not getattr(p, "_starting", True) and t.is_alive() and time.monotonic() < deadline:
            time.sleep(0.0005)  # until start_job is reading the file
        p.cancel()
        t.join(60)
        out = p.wait_job(10)
        time.sleep(0.3)
        assert out.state == "cancelled", out
        assert len(sim.records()) - n0 < 5 and p.status().state == "idle"
    finally:
        p.disconnect()
