"""Job settings, G-code checks and the worker process (bad input -> a reason, never a crash)."""

from __future__ import annotations

from pathlib import Path

import pytest

from camber.host.errors import CamberError
from camber.host.worker import Worker, check_gcode, read_sidecar, validate_settings


def test_settings_mirror_slice_flags(tmp_path: Path) -> None:
    f = tmp_path / "part.yaml"
    f.write_text("surface: quadratic:A=0.01,B=0.01\nlayer_height: 0.2\nperimeters: 3\n"
                 "infill: 0.25\nprofile: marlin-generic\n")
    assert read_sidecar(f) == {"surface": "quadratic:A=0.01,B=0.01", "layer_height": 0.2,
                               "perimeters": 3, "infill": 0.25, "profile": "marlin-generic"}


@pytest.mark.parametrize(("text", "expect"), [
    ("colour: red\n", "colour: unknown key"),
    ("infill: 2\n", "infill: must be <= 1"),
    ("surface: wavy\n", "surface: bad surface 'wavy'"),
    ("layer_height: [1\n", "not valid YAML at line"),
    ("!!python/object/apply:os.system ['echo hi']\n", "not valid YAML"),
    ("- 1\n", "expected a mapping"),
])
def test_bad_sidecar_one_line(tmp_path: Path, text: str, expect: str) -> None:
    f = tmp_path / "part.yaml"
    f.write_text(text)
    with pytest.raises(CamberError) as info:
        read_sidecar(f)
    assert expect in info.value.line() and "\n" not in info.value.line()
    assert info.value.line().startswith("part.yaml: ")


def test_settings_from_api() -> None:
    assert validate_settings({"infill": 0.5}, "settings") == {"infill": 0.5}
    with pytest.raises(CamberError):
        validate_settings({"perimeters": "many"}, "settings")


def test_check_gcode(tmp_path: Path) -> None:
    good = tmp_path / "good.gcode"
    good.write_text(";ESTIMATED_TIME_S:12.5\nG28\n;LAYER:0\nG1 X1 Y1 E0.1 ; go\n;LAYER:1\nM105\n")
    r = check_gcode(good)
    assert r.ok and r.layer_count == 2 and r.stats == {"commands": 3, "layers": 2,
                                                       "est_time_s": 12.5}
    cases = {
        b"\x00\x01\xffbinary": "not ASCII",
        b"G28\nhello world\n": "line 2: not a G-code command",
        b"G1 X" + b"1" * 100 + b"\n": "longer than",
        b"; only comments\n\n": "no G-code commands",
        b"G1 X1\x07\n": "control characters",
    }
    for data, expect in cases.items():
        bad = tmp_path / "bad.gcode"
        bad.write_bytes(data)
        r = check_gcode(bad)
        assert not r.ok and expect in r.reason, (data, r.reason)


def test_check_gcode_uses_the_streamers_rules(tmp_path: Path) -> None:
    """A command the printer would refuse when streaming (83 characters, or a `*` that would
    read as a checksum) fails at preparation with the streamer's reason, not at print time; a
    PrusaSlicer file's `;LAYER_CHANGE` marks count as layers, as the streamer counts them."""
    from camber.host.jobfile import scan

    for cmd, expect in (("G1 X" + "1" * 79, "command of 83 characters is longer than"),
                        ("M117 a*b", "'*' inside a command")):
        bad = tmp_path / "bad.gcode"
        bad.write_text(f"G28\n;LAYER:0\n{cmd}\nG1 X1\n")
        with pytest.raises(CamberError):
            scan(bad)
        r = check_gcode(bad)
        assert not r.ok and r.reason.startswith("line 3: ") and expect in r.reason, r.reason
        assert "\n" not in r.reason
    fits = tmp_path / "fits.gcode"
    fits.write_text("G1 X" + "1" * 78 + "\n")  # 82 characters: what the streamer sends
    assert check_gcode(fits).ok and scan(fits).commands == 1
    prusa = tmp_path / "prusa.gcode"
    prusa.write_text("G28\n;LAYER_CHANGE\nG1 Z0.2\n;LAYER_CHANGE\nG1 Z0.4\n")
    r = check_gcode(prusa)
    assert r.ok and r.layer_count == 2 == scan(prusa).layer_count


def test_profile_setting_names_only(tmp_path: Path) -> None:
    """A job's `profile` must be a shipped profile name or the daemon's own one: a path (which
    would make the daemon read any YAML on the host and echo its errors) fails that job."""
    from camber.host.worker import prepare, profile_problem

    secret = tmp_path / "secret.yaml"
    secret.write_text("password: hunter2\n")
    g = tmp_path / "a.gcode"
    g.write_text("G28\n")
    for wanted in (str(secret), "/etc/x.yaml", "../../x.yaml", "x.yml", "marlin-generic/..",
                   "", 5):
        r = prepare("gcode", str(g), "", {"profile": wanted}, "marlin-generic")
        assert not r.ok and "not a shipped profile name" in r.reason, (wanted, r.reason)
        assert "hunter2" not in r.reason and "password" not in r.reason
        assert "\n" not in r.reason
    assert profile_problem({"profile": "ender-3"}, "marlin-generic") is None
    assert profile_problem({}, "marlin-generic") is None
    # the daemon's own configured profile, even when that is a path, is accepted
    assert profile_problem({"profile": "/srv/my.yaml"}, "/srv/my.yaml") is None
    r = prepare("model", str(tmp_path / "none.stl"), str(tmp_path / "o.gcode"),
                {"profile": str(secret)}, "marlin-generic")
    assert not r.ok and "not a shipped profile name" in r.reason


async def test_worker_process_runs_checks(tmp_path: Path) -> None:
    g = tmp_path / "a.gcode"
    g.write_text("G28\nG1 X1\n")
    w = Worker(timeout_s=60)
    try:
        r = await w.run("gcode", str(g), "", {}, "marlin-generic")
        assert r.ok and r.gcode == str(g)
        r = await w.run("other", str(g), "", {}, "marlin-generic")
        assert not r.ok and "cannot print" in r.reason
    finally:
        w.close()


def _box(path: Path, size: tuple[float, float, float] = (10, 10, 1.2)) -> Path:
    import trimesh

    trimesh.creation.box(size).export(path)
    return path


async def test_worker_slices_checks_and_refuses(tmp_path: Path) -> None:
    """The real pipeline in the worker process: a box slices into G-code with layer marks;
    garbage, a surface the head cannot clear and a foreign profile each fail with a reason."""
    from camber.host import preview

    box = _box(tmp_path / "box.stl")
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00garbage" * 50)
    w = Worker(timeout_s=120)
    try:
        r = await w.run("model", str(box), str(tmp_path / "box.gcode"),
                        {"surface": "quadratic:A=0.005,B=0.005", "perimeters": 1}, "marlin-generic")
        assert r.ok, r.reason
        assert r.layer_count is not None and r.layer_count >= 5
        assert preview.layer_paths(r.gcode or "", 0)["layer_count"] == r.layer_count
        bad = await w.run("model", str(junk), str(tmp_path / "j.gcode"), {}, "marlin-generic")
        assert not bad.ok and "junk.stl" in bad.reason
        steep = await w.run("model", str(_box(tmp_path / "steep.stl", (8, 8, 1))),
                            str(tmp_path / "t.gcode"),
                            {"surface": "quadratic:A=0.2,B=0.2", "layer_height": 0.3},
                            "marlin-generic")
        assert not steep.ok and steep.not_printable and "not printable: layer" in steep.reason
        other = await w.run("model", str(box), str(tmp_path / "o.gcode"),
                            {"profile": "ender-3"}, "marlin-generic")
        assert not other.ok and "not the printer's profile" in other.reason
    finally:
        w.close()


async def test_worker_timeout_and_crash_fail_one_job(tmp_path: Path) -> None:
    """A job that takes too long, or a worker process that dies, fails that job only; the
    next job gets a fresh worker process."""
    import asyncio
    import os
    import signal

    box = _box(tmp_path / "box.stl")
    g = tmp_path / "a.gcode"
    g.write_text("G28\n")
    w = Worker(timeout_s=0.2)  # less than a spawn start plus numpy imports
    try:
        r = await w.run("model", str(box), str(tmp_path / "b.gcode"), {}, "marlin-generic")
        assert not r.ok and "longer than" in r.reason
        w.timeout_s = 120
        assert (await w.run("gcode", str(g), "", {}, "marlin-generic")).ok
        task = asyncio.create_task(w.run("model", str(box), str(tmp_path / "c.gcode"), {},
                                         "marlin-generic"))
        await asyncio.sleep(0.05)
        pool = w._pool
        assert pool is not None
        for proc in list(pool._processes.values()):
            assert proc.pid is not None
            os.kill(proc.pid, signal.SIGKILL)
        r = await task
        assert not r.ok and "died" in r.reason
        assert (await w.run("gcode", str(g), "", {}, "marlin-generic")).ok
    finally:
        w.close()
