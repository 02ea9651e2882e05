"""`camber demo`: the headless demo prints its sample part to completion (two at once, each on
its own port and folder), runs one after another in the same folder, and its children end with
it, also on SIGHUP."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proctree import alive, tree

pytestmark = pytest.mark.timeout(240)


def demo_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "camber.host.cli", "demo", *args]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONUNBUFFERED="1")


def test_two_headless_demos_at_once_complete(tmp_path: Path) -> None:
    procs = [subprocess.Popen(demo_cmd("--headless", "--exit-when-done", "--time-scale", "0.02"),
                              cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=200) for p in procs]
    apis = []
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, out + err
        assert "camber demo: the print completed" in out
        m = re.search(r"daemon pid=(\d+) api=(\S+) inbox=(\S+) folder=(\S+)", out)
        assert m, out
        apis.append(m.group(2))
        assert not alive({int(m.group(1))}), "the daemon outlived the demo"
        assert not Path(m.group(4)).exists(), "the temp folder was left behind"
        assert "printing" in out  # it followed the job through the print
    assert apis[0] != apis[1]


def test_demo_twice_in_one_folder(tmp_path: Path) -> None:
    for _ in range(2):
        r = subprocess.run(demo_cmd("--headless", "--exit-when-done", "--time-scale", "0",
                                    "--dir", str(tmp_path / "runs")),
                           cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=200)
        assert r.returncode == 0, r.stdout + r.stderr
        time.sleep(1.1)  # run folders are named by the second
    runs = sorted((tmp_path / "runs").iterdir())
    assert len(runs) == 2
    for run in runs:
        done = list((run / "data" / "inbox" / "done").glob("*.stl"))
        assert [p.name for p in done] == ["camber-demo-dome.stl"], list(run.rglob("*"))


def test_sighup_ends_the_daemon_and_simulator(tmp_path: Path) -> None:
    proc = subprocess.Popen(demo_cmd("--headless", "--time-scale", "1"), cwd=tmp_path,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    pgid = None
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"daemon pid=(\d+)", line)
        if m:
            pgid = int(m.group(1))
            break
        if not line and proc.poll() is not None:
            break
    assert pgid is not None, proc.stderr.read() if proc.stderr else ""
    # Wait until the daemon has started its simulator (a child of the daemon).
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(tree(pgid)) < 2:
        time.sleep(0.2)
    children = tree(pgid)
    assert len(children) >= 2, children
    proc.send_signal(signal.SIGHUP)
    proc.communicate(timeout=60)
    assert proc.returncode != 0
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and alive(children):
        time.sleep(0.2)
    assert not alive(children), "children outlived the demo after SIGHUP"


def test_headless_demo_that_does_not_complete_exits_1_with_the_reason(tmp_path: Path) -> None:
    r = subprocess.run(demo_cmd("--headless", "--exit-when-done", "--time-scale", "1",
                                "--timeout", "3"),
                       cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "error: the demo print ended timeout: the print did not finish within 3 s" in r.stderr
    m = re.search(r"daemon pid=(\d+)", r.stdout)
    assert m and not alive({int(m.group(1))})
