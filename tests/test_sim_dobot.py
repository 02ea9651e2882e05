"""`camber sim dobot`: the binary protocol over a real pty, the queue, alarms, kinematics."""

from __future__ import annotations

import math
import struct
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st
from simproc import sim_factory

from camber.simulator.dobot import checksum, frame
from camber.simulator.dobot_kinematics import Joints, forward, inverse
from camber.simulator.profile import load_profile

__all__ = ["sim_factory"]

ARM = load_profile("dobot-magician-native").arm
assert ARM is not None


class Arm:
    """A pyserial port on the Dobot simulator with frame helpers."""

    def __init__(self, port: str) -> None:
        self.s = serial.Serial(port, 115200, timeout=2)
        time.sleep(0.1)

    def ask(self, data: bytes) -> tuple[int, int, bytes]:
        self.s.write(data)
        return self.reply()

    def reply(self) -> tuple[int, int, bytes]:
        head = self.s.read(3)
        assert head[:2] == b"\xaa\xaa", head
        rest = self.s.read(head[2] + 1)
        payload = rest[:-1]
        assert checksum(payload) == rest[-1]
        return payload[0], payload[1], payload[2:]

    def ptp(self, x: float, y: float, z: float, mode: int = 2) -> int:
        cid, ctrl, params = self.ask(frame(84, 3, struct.pack("<Bffff", mode, x, y, z, 0.0)))
        assert (cid, ctrl) == (84, 3)
        return int(struct.unpack("<Q", params)[0])

    def index(self) -> int:
        return int(struct.unpack("<Q", self.ask(frame(246, 0))[2])[0])

    def left(self) -> int:
        return int(struct.unpack("<I", self.ask(frame(247, 0))[2])[0])

    def pose(self) -> tuple[float, ...]:
        return struct.unpack("<8f", self.ask(bytes.fromhex("AAAA020A00F6"))[2])


def test_frame_examples_from_the_design() -> None:
    assert frame(10, 0) == bytes.fromhex("AAAA020A00F6")
    assert frame(240, 1) == bytes.fromhex("AAAA02F0010F")


def test_get_pose_bytes(sim_factory) -> None:  # type: ignore[no-untyped-def]
    arm = Arm(sim_factory("dobot").port)
    arm.s.write(bytes.fromhex("AAAA020A00F6"))
    raw = arm.s.read(38)
    assert raw[:5] == bytes.fromhex("AAAA220A00") and len(raw) == 38
    x, y, z, _r, j1, j2, j3, _ = struct.unpack("<8f", raw[5:37])
    assert (x, y, z) == (200.0, 0.0, 50.0)
    fx, fy, fz = forward(ARM, Joints(j1, j2, j3))
    assert math.dist((fx, fy, fz), (x, y, z)) < 0.01


def test_queue_indices_moves_and_log(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", time_scale=0.05)
    arm = Arm(sim.port)
    assert arm.ask(frame(245, 1))[:2] == (245, 1)  # clear
    assert arm.ask(frame(240, 1)) == (240, 1, b"")  # start
    i1 = arm.ptp(220, 20, 0)
    i2 = arm.ptp(240, -20, 10)
    assert (i1, i2) == (1, 2)
    assert arm.index() < 2  # 56 mm at 100 mm/s x 0.05: still moving
    assert arm.left() >= 30
    deadline = time.monotonic() + 5
    while arm.index() < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert arm.pose()[:3] == pytest.approx((240, -20, 10), abs=1e-3)
    recs = sim.records()
    assert [r["index"] for r in recs] == [1, 2]
    assert recs[1]["cmd"] == "SetPTPCmd mode=2 x=240.000 y=-20.000 z=10.000 r=0.000"
    assert recs[1]["pos"] == [240.0, -20.0, 10.0]


def test_all_queued_commands(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot")
    arm = Arm(sim.port)
    sends = [
        frame(83, 3, struct.pack("<ff", 80, 50)),  # SetPTPCommonParams
        frame(90, 3, struct.pack("<fffB", 100, 50, 100, 0)),  # SetCPParams
        frame(31, 3, struct.pack("<I", 0)),  # SetHOMECmd
        frame(135, 3, struct.pack("<BBi", 0, 1, 500)),  # SetEMotor
        frame(91, 3, struct.pack("<Bffff", 1, 210, 0, 0, 20)),  # SetCPCmd, 50 mm at 20 mm/s
        frame(110, 3, struct.pack("<I", 100)),  # SetWAITCmd
        frame(136, 3, struct.pack("<BBiI", 0, 1, 1000, 300)),  # SetEMotorS
    ]
    indices = []
    for data in sends:
        cid, ctrl, params = arm.ask(data)
        assert (cid, ctrl) == (data[3], 3)
        indices.append(struct.unpack("<Q", params)[0])
    assert indices == list(range(1, 8))
    assert arm.index() == 7
    recs = sim.records()
    assert [r["cmd"].split()[0] for r in recs] == [
        "SetPTPCommonParams", "SetCPParams", "SetHOMECmd", "SetEMotor", "SetCPCmd",
        "SetWAITCmd", "SetEMotorS"]
    assert recs[4]["pos"] == [210.0, 0.0, 0.0]
    cp_s = math.dist((200, 0, 50), (210, 0, 0)) / 20  # from home, at 20 mm/s
    assert recs[4]["e"] == pytest.approx(500 * cp_s, abs=0.01)  # 500 pulses/s meanwhile
    assert recs[6]["e"] == pytest.approx(500 * cp_s + 300, abs=0.01)


def test_unreachable_target_raises_ik_alarm(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot")
    arm = Arm(sim.port)
    arm.ptp(500, 0, 0)
    _, _, bits = arm.ask(frame(20, 0))
    assert len(bits) == 16 and bits[0x11 // 8] & (1 << (0x11 % 8))
    assert arm.pose()[:3] == (200.0, 0.0, 50.0)  # did not move
    assert arm.ask(frame(20, 1)) == (20, 1, b"")  # ClearAllAlarmsState
    assert arm.ask(frame(20, 0))[2] == bytes(16)
    assert sim.records()[0]["alarm"] == 0x11


def test_queue_depth_stop_and_force_stop(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", time_scale=1.0, args=["--queue-depth", "3"])
    arm = Arm(sim.port)
    for k in range(3):
        arm.ptp(200 + 30 * (k % 2), 0, 0)
    assert arm.left() == 0
    _cid, _ctrl, params = arm.ask(frame(84, 3, struct.pack("<Bffff", 2, 210, 0, 0, 0)))
    assert params == b""  # queue full: no index
    arm.ask(frame(242, 1))  # force stop: the running move ends where the arm is
    arm.ask(frame(245, 1))  # clear
    assert arm.left() == 3
    assert sim.stop()["queue_overflows"] == 1


def test_resync_on_garbage_and_bad_checksum(sim_factory) -> None:  # type: ignore[no-untyped-def]
    arm = Arm(sim_factory("dobot").port)
    bad = bytearray(frame(246, 0))
    bad[-1] ^= 0xFF
    arm.s.write(b"\x13\xaa\x00\xaa\xaa\xff" + bytes(bad) + frame(246, 0))
    assert arm.reply()[0] == 246
    arm.s.timeout = 0.2
    assert arm.s.read(1) == b""  # the bad frame got no reply


def test_drop_reply_and_garbage_faults(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", args=["--faults", "drop-reply=0.3,garbage=0.3", "--seed", "7"])
    arm = Arm(sim.port)
    for _ in range(40):
        arm.s.write(frame(246, 0))
        time.sleep(0.002)
    time.sleep(0.2)
    data = arm.s.read(arm.s.in_waiting)
    frames = data.count(frame(246, 0, struct.pack("<Q", 0)))
    summary = sim.stop()
    assert frames == 40 - summary["faults"]["drop_reply"] and frames < 40
    assert summary["faults"]["garbage"] > 0 and len(data) > frames * 14


def test_dobot_marlin_firmware_has_the_arm_workspace(sim_factory) -> None:  # type: ignore[no-untyped-def]
    from test_sim_marlin_pty import Link, numbered

    sim = sim_factory("dobot", args=["--firmware", "marlin"])
    link = Link(sim.port)
    link.send(numbered(1, "G1 X400 Y0 Z-100"))  # beyond x max 320, z min -60: clamped
    link.until("ok")
    link.send(numbered(2, "G1 X125 Y5 Z-60"))  # inside the box, beyond a joint limit
    assert link.until("ok")[0] == "echo:Unreachable destination"
    link.send(b"M115\n")
    assert "MACHINE_TYPE:Dobot Magician" in link.until("ok")[0]
    recs = sim.records()
    assert recs[0]["pos"] == [320.0, 0.0, -60.0] and recs[0]["clamped"]
    assert recs[1]["unreachable"] and recs[1]["pos"] == [320.0, 0.0, -60.0]
    link.s.close()


@settings(max_examples=200, deadline=None)
@given(j1=st.floats(-90, 90), j2=st.floats(0, 85), j3=st.floats(-10, 95))
def test_inverse_kinematics_round_trip(j1: float, j2: float, j3: float) -> None:
    assert ARM is not None
    if not -60 <= j3 - j2 <= 80:
        return
    x, y, z = forward(ARM, Joints(j1, j2, j3))
    joints, alarm = inverse(ARM, x, y, z)
    assert alarm == 0 and joints is not None
    assert math.dist(forward(ARM, joints), (x, y, z)) < 1e-6


def test_dobot_reset_at_loses_the_queue(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", args=["--faults", "reset-at=3"])
    arm = Arm(sim.port)
    for k in range(3):
        arm.ptp(210 + k, 0, 0)
    assert arm.index() == 0  # the arm rebooted: indices start over
    assert arm.pose()[:3] == (200.0, 0.0, 50.0)
    assert len(sim.records()) == 2
    assert arm.ptp(220, 0, 0) == 1


def test_dobot_disconnect_at(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", args=["--faults", "disconnect-at=2", "--reconnect-after", "0.2"])
    arm = Arm(sim.port)
    arm.ptp(210, 0, 0)
    arm.s.write(frame(84, 3, struct.pack("<Bffff", 2, 220, 0, 0, 0)))
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            arm.s.read(1)
    arm.s.close()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            again = Arm(sim.port)
            break
        except (serial.SerialException, OSError):
            time.sleep(0.1)
    assert again.index() == 1  # the arm kept its state; the second move never ran
    assert sim.stop()["disconnects"] == 1
    again.s.close()


def test_dobot_corrupt_frames_get_no_reply(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot", args=["--faults", "corrupt=0.02", "--seed", "3"])
    arm = Arm(sim.port)
    for _ in range(100):
        arm.s.write(frame(246, 0))
        time.sleep(0.001)
    time.sleep(0.2)
    data = arm.s.read(arm.s.in_waiting)
    good = data.count(frame(246, 0, struct.pack("<Q", 0)))
    summary = sim.stop()
    assert summary["bad_checksum"] > 0 and summary["faults"]["corrupt_out"] > 0
    assert good < 100 - summary["bad_checksum"] + 1


def test_queue_stop_and_start(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot")
    arm = Arm(sim.port)
    arm.ask(frame(241, 1))  # stop: commands wait in the queue
    arm.ptp(230, 0, 0)
    assert arm.index() == 0 and arm.left() == 31
    arm.ask(frame(240, 1))
    assert arm.index() == 1
    assert sim.records()[0]["pos"] == [230.0, 0.0, 0.0]


def test_immediate_emotor_and_unqueued_move(sim_factory) -> None:  # type: ignore[no-untyped-def]
    sim = sim_factory("dobot")
    arm = Arm(sim.port)
    assert arm.ask(frame(135, 1, struct.pack("<BBi", 0, 1, 100))) == (135, 1, b"")
    assert arm.ask(frame(84, 1, struct.pack("<Bffff", 2, 210, 0, 50, 0))) == (84, 1, b"")
    assert arm.index() == 1
    recs = sim.records()
    assert recs[0]["cmd"] == "SetEMotor index=0 enable=1 speed=100" and recs[0]["index"] is None
    assert recs[1]["e"] == pytest.approx(100 * 10 / 100)  # 10 mm at 100 mm/s
