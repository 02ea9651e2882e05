"""The SQLite job store: states, order, cancel, reorder, history and recovery after a crash."""

from __future__ import annotations

from pathlib import Path

import pytest

from camber.host.jobs import JobStore, JobStoreError


def _store(tmp_path: Path) -> JobStore:
    return JobStore(tmp_path / "jobs.sqlite3")


def test_add_list_and_states(tmp_path: Path) -> None:
    s = _store(tmp_path)
    a = s.add("a.stl", "/x/a.stl", "inbox", settings={"infill": 0.3})
    b = s.add("b.gcode", "/x/b.gcode", "api")
    assert [j.id for j in s.queue()] == [a.id, b.id]
    assert s.get(a.id).settings == {"infill": 0.3}
    s.set_state(a.id, "slicing")
    s.set_state(a.id, "ready", gcode="/x/a.gcode", stats={"layers": 5}, layer_count=5)
    s.set_state(a.id, "printing")
    job = s.get(a.id)
    assert job.started is not None and job.finished is None and job.stats == {"layers": 5}
    assert s.active() is not None and s.active().id == a.id  # type: ignore[union-attr]
    s.set_state(a.id, "done", "printed")
    job = s.get(a.id)
    assert job.finished is not None and job.finished >= job.started  # type: ignore[operator]
    assert [h["state"] for h in s.history(a.id)] == ["queued", "slicing", "ready", "printing",
                                                     "done"]
    d = job.to_dict()
    for key in ("id", "name", "file", "state", "reason", "created", "started", "finished",
                "settings", "stats", "progress", "layer", "layer_count"):
        assert key in d
    with pytest.raises(JobStoreError):
        s.set_state(a.id, "bogus")
    with pytest.raises(JobStoreError):
        s.get(999)


def test_move_and_cancel(tmp_path: Path) -> None:
    s = _store(tmp_path)
    ids = [s.add(f"{n}.stl", f"/x/{n}.stl", "inbox").id for n in "abcd"]
    s.move(ids[3], 0)
    assert [j.id for j in s.queue()] == [ids[3], ids[0], ids[1], ids[2]]
    s.move(ids[3], 99)
    assert [j.id for j in s.queue()] == [ids[0], ids[1], ids[2], ids[3]]
    s.move(ids[0], 2)
    assert [j.id for j in s.queue()] == [ids[1], ids[2], ids[0], ids[3]]
    s.cancel(ids[2])
    assert s.get(ids[2]).state == "cancelled"
    assert ids[2] not in [j.id for j in s.queue()]
    with pytest.raises(JobStoreError):
        s.cancel(ids[2])
    with pytest.raises(JobStoreError):
        s.move(ids[2], 0)


def test_recover_after_crash(tmp_path: Path) -> None:
    s = _store(tmp_path)
    a = s.add("a.stl", "/x/a.stl", "inbox")
    b = s.add("b.stl", "/x/b.stl", "inbox")
    c = s.add("c.stl", "/x/c.stl", "inbox")
    d = s.add("d.stl", "/x/d.stl", "inbox")
    s.set_state(a.id, "printing")
    s.update(a.id, progress=0.5, layer=3)
    s.set_state(b.id, "slicing")
    s.set_state(d.id, "done")
    s.close()  # as if killed: a new store opens the same file
    s2 = JobStore(tmp_path / "jobs.sqlite3")
    changed = s2.recover()
    assert {j.id for j in changed} == {a.id, b.id}
    assert s2.get(a.id).state == "interrupted"
    assert "50%" in s2.get(a.id).reason
    assert s2.get(b.id).state == "queued"
    assert s2.get(c.id).state == "queued"
    assert s2.get(d.id).state == "done"
    ro = JobStore(tmp_path / "jobs.sqlite3", readonly=True)
    assert len(ro.all_jobs()) == 4
