"""The daemon's file keeping: the key made once (mode 0600), old jobs' G-code and uploads
removed after `jobs.keep_files_days` while their records and the inbox's done/ stay."""

from __future__ import annotations

import time
from pathlib import Path

from camber.host import config
from camber.host.daemon import Daemon, load_or_make_key


def test_key_made_once(tmp_path: Path) -> None:
    k1 = load_or_make_key(tmp_path)
    assert len(k1) == 32 and (tmp_path / "api-key").stat().st_mode & 0o777 == 0o600
    assert load_or_make_key(tmp_path) == k1


def test_cleanup_old_job_files(tmp_path: Path) -> None:
    cfg = config.apply_overrides(config.load(None), data=str(tmp_path / "data"))
    d = Daemon(cfg)
    try:
        old_g, new_g = d.gcode_dir / "1.gcode", d.gcode_dir / "2.gcode"
        up = d.uploads / "old.gcode"
        for f in (old_g, new_g, up):
            f.write_text("G28\n")
        done_file = d.inbox_dir / "done" / "part.stl"
        done_file.write_text("x")
        a = d.store.add("old.gcode", str(up), "api")
        d.store.set_state(a.id, "done", gcode=str(old_g))
        b = d.store.add("part.stl", str(done_file), "inbox")
        d.store.set_state(b.id, "done", gcode=str(new_g))
        c = d.store.add("waiting.gcode", str(d.uploads / "w.gcode"), "api")
        assert d.cleanup_files(now=time.time() + 10 * 86400) == 0  # 30 days by default
        assert d.cleanup_files(now=time.time() + 31 * 86400) == 3
        assert not old_g.exists() and not new_g.exists() and not up.exists()
        assert done_file.exists()  # the user's done/ folder is never touched
        assert d.store.get(a.id).gcode is None and d.store.get(a.id).state == "done"
        assert d.store.get(c.id).state == "queued"
    finally:
        d.store.close()


def test_cli_lookup_of_url_and_key_shared_and_robust(tmp_path: Path) -> None:
    """`camber jobs` and `camber dashboard` read the daemon's URL and key from its data folder
    with one function: a damaged daemon.json or api-key is "not found", never a traceback."""
    import subprocess
    import sys

    from camber.host.commands.dashboard import from_data_folder
    from camber.host.daemon import INFO_NAME, KEY_NAME

    data = tmp_path / "data"
    data.mkdir()
    (data / INFO_NAME).write_text('{"api": "http://127.0.0.1:1", "pid": 1}')
    (data / KEY_NAME).write_text("k3y\n")
    assert from_data_folder(data) == ("http://127.0.0.1:1", "k3y")
    (data / INFO_NAME).write_text("[1, 2]")  # valid JSON, not the daemon's
    (data / KEY_NAME).unlink()
    (data / KEY_NAME).mkdir()  # unreadable as a file
    assert from_data_folder(data) == (None, None)
    r = subprocess.run([sys.executable, "-m", "camber.host.cli", "jobs", "--data", str(data)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "no job database here" in r.stderr
