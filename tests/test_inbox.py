"""The inbox watcher: complete files only, sidecars before or after, partial names left alone,
everything else reported, and files in processing/ re-taken after a crash."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

from camber.host.config import InboxConfig
from camber.host.inbox import Arrival, Inbox, is_being_written, kind_of

CFG = InboxConfig(stable_s=1.0, sidecar_wait_s=2.0, orphan_sidecar_s=10.0, poll_s=0.05)


def _inbox(tmp_path: Path, cfg: InboxConfig = CFG) -> tuple[Inbox, list[Arrival]]:
    got: list[Arrival] = []
    return Inbox(tmp_path / "inbox", cfg, got.append), got


def test_names() -> None:
    assert is_being_written(".part.stl") and is_being_written("a.stl.part")
    assert is_being_written("a.stl.tmp") and not is_being_written("part.stl")
    assert kind_of("A.STL") == "model" and kind_of("x.gcode") == "gcode"
    assert kind_of("x.yaml") == "sidecar" and kind_of("x.exe") == "other"


def test_waits_for_stable_size_and_sidecar_after(tmp_path: Path) -> None:
    box, got = _inbox(tmp_path)
    stl = box.folder / "part.stl"
    stl.write_bytes(b"solid x\n")
    assert box.scan(now=0.0) == []
    with stl.open("ab") as f:  # still growing
        f.write(b"more\n")
    assert box.scan(now=0.9) == []
    assert box.scan(now=1.5) == []  # unchanged for 0.6 s only
    assert box.scan(now=2.0) == []  # stable now, waiting for a sidecar
    (box.folder / "part.yaml").write_text("infill: 0.3\n")
    assert box.scan(now=2.5) == []  # the sidecar itself must be stable
    taken = box.scan(now=3.6)
    assert len(taken) == 1 and got == taken
    a = taken[0]
    assert a.name == "part.stl" and a.kind == "model" and a.problem is None
    assert a.path == box.processing / "part.stl" and a.path.read_bytes().endswith(b"more\n")
    assert a.sidecar == box.processing / "part.yaml" and a.sidecar_name == "part.yaml"
    assert not stl.exists()


def test_sidecar_before_and_model_alone(tmp_path: Path) -> None:
    box, _ = _inbox(tmp_path)
    (box.folder / "a.yaml").write_text("perimeters: 3\n")
    box.scan(now=0.0)
    box.scan(now=5.0)  # a sidecar alone waits for its model
    (box.folder / "a.stl").write_bytes(b"x")
    (box.folder / "b.stl").write_bytes(b"y")
    box.scan(now=6.0)
    taken = box.scan(now=7.1)  # a.stl with its sidecar at once, b.stl still waits
    assert [t.name for t in taken] == ["a.stl"] and taken[0].sidecar_name == "a.yaml"
    taken = box.scan(now=9.2)
    assert [t.name for t in taken] == ["b.stl"] and taken[0].sidecar is None


def test_partial_names_left_alone_others_reported(tmp_path: Path) -> None:
    box, _ = _inbox(tmp_path)
    for name in (".hidden.stl", "big.stl.part", "x.gcode.tmp"):
        (box.folder / name).write_bytes(b"partial")
    (box.folder / "notes.txt").write_text("hello")
    (box.folder / "lonely.yaml").write_text("infill: 1\n")
    (box.folder / "sub").mkdir()
    (box.folder / "passwd.stl").symlink_to("/etc/passwd")
    box.scan(now=0.0)
    taken = box.scan(now=1.5)
    by_name = {t.name: t for t in taken}
    assert set(by_name) == {"notes.txt", "sub", "passwd.stl"}
    assert "symbolic link" in (by_name["passwd.stl"].problem or "")
    assert "not a model" in (by_name["notes.txt"].problem or "")
    assert "folder" in (by_name["sub"].problem or "")
    taken = box.scan(now=12.0)
    assert [t.name for t in taken] == ["lonely.yaml"]
    assert "no model" in (taken[0].problem or "")
    left = sorted(p.name for p in box.folder.iterdir())
    assert left == [".hidden.stl", "big.stl.part", "done", "failed", "processing",
                    "x.gcode.tmp"]


def test_same_name_twice_and_finish(tmp_path: Path) -> None:
    box, _ = _inbox(tmp_path, InboxConfig(stable_s=0, sidecar_wait_s=0))
    (box.folder / "p.gcode").write_text("G28\n")
    first = box.scan(now=0.0)[0]
    (box.folder / "p.gcode").write_text("G28\n")
    second = box.scan(now=1.0)[0]
    assert first.path != second.path and second.path.parent == box.processing
    done = box.finish(first.path, first.name, ok=True)
    assert done == box.folder / "done" / "p.gcode"
    failed = box.finish(second.path, second.name, ok=False, reason="line 1: bad")
    assert failed == box.folder / "failed" / "p.gcode"
    assert (box.folder / "failed" / "p.gcode.reason.txt").read_text() == "line 1: bad\n"


def test_untaken_after_crash(tmp_path: Path) -> None:
    box, _ = _inbox(tmp_path)
    (box.processing / "a.stl").write_bytes(b"x")
    (box.processing / "a.yaml").write_text("infill: 0.5\n")
    (box.processing / "b.gcode").write_text("G28\n")
    known = {str(box.processing / "b.gcode")}
    out = box.untaken(known)
    assert [(a.name, a.sidecar_name) for a in out] == [("a.stl", "a.yaml")]


async def test_watchfiles_rename_in(tmp_path: Path) -> None:
    """With real file events: a file renamed in from a .part name is taken without waiting
    for stable_s; one written in place waits for it."""
    got: list[Arrival] = []
    box = Inbox(tmp_path / "inbox", InboxConfig(stable_s=30, sidecar_wait_s=0, poll_s=0.1),
                got.append)
    stop = asyncio.Event()
    task = asyncio.create_task(box.run(stop))
    try:
        await asyncio.sleep(0.3)
        (box.folder / "slow.gcode").write_text("G28\n")
        (box.folder / "fast.gcode.part").write_text("G28\n")
        os.rename(box.folder / "fast.gcode.part", box.folder / "fast.gcode")
        for _ in range(100):
            if got:
                break
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.3)
        assert [a.name for a in got] == ["fast.gcode"]
        assert box.watching == "watchfiles"
    finally:
        stop.set()
        await asyncio.wait_for(task, 5)
