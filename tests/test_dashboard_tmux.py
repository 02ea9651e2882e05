"""The dashboard as a person sees it: in a real terminal (tmux) at 80x24 and at 160x48,
captured with capture-pane and checked for what must be readable; `q` quits."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from proctree import alive, tree

pytestmark = pytest.mark.timeout(120)

KEYS_SHOWN = ("Pause", "Resume", "Cancel", "E-stop", "Connect", "Next", "Console", "Quit")
PANELS = ("Temperatures", "Job", "Layer preview", "Queue", "Events")


SOCKET = f"camber-test-{os.getpid()}"  # our own tmux server, never anyone else's


def tmux(*args: str) -> str:
    """Run a tmux command on this test run's own server (retried once: a server that just
    lost its last session may still be exiting)."""
    for attempt in range(3):
        r = subprocess.run(["tmux", "-L", SOCKET, "-f", "/dev/null", *args],
                           capture_output=True, text=True, timeout=20)
        if r.returncode == 0:
            return r.stdout
        time.sleep(0.5 * (attempt + 1))
    raise AssertionError(f"tmux {args[0]} failed: {r.stderr}")


def end_session(session: str) -> None:
    """Kill our session; once our server has no session left, remove its socket file."""
    subprocess.run(["tmux", "-L", SOCKET, "kill-session", "-t", session], capture_output=True,
                   timeout=20)
    if subprocess.run(["tmux", "-L", SOCKET, "ls"], capture_output=True, timeout=20).returncode:
        base = Path(os.environ.get("TMUX_TMPDIR") or "/tmp") / f"tmux-{os.getuid()}"
        (base / SOCKET).unlink(missing_ok=True)


def capture(session: str) -> str:
    return tmux("capture-pane", "-p", "-t", session)


def wait_for(session: str, pattern: str, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    text = ""
    while time.monotonic() < deadline:
        text = capture(session)
        if re.search(pattern, text):
            return text
        time.sleep(0.3)
    pytest.fail(f"{pattern!r} never showed in the terminal:\n{text}")


def wait_all(session: str, words: tuple[str, ...], patterns: tuple[str, ...],
             timeout: float) -> str:
    """Capture until every word and pattern shows (a frame can be caught half drawn)."""
    deadline = time.monotonic() + timeout
    missing: list[str] = []
    text = ""
    while time.monotonic() < deadline:
        text = capture(session)
        missing = [w for w in words if w not in text]
        missing += [p for p in patterns if not re.search(p, text)]
        if not missing:
            return text
        time.sleep(0.3)
    pytest.fail(f"{missing} never showed in the terminal:\n{text}")


def test_demo_in_tmux_is_readable_at_80x24_and_160x48(tmp_path: Path) -> None:
    """`camber demo` at 80x24, and a second `camber dashboard` on the same daemon at 160x48.
    Commands run under `env -u COLUMNS -u LINES`: pytest exports COLUMNS/LINES, which would
    override the terminal's real size."""
    if shutil.which("tmux") is None:
        pytest.skip("tmux is not installed (apt-get install tmux)")
    small_s = f"camber-demo-{tmp_path.name}"[:60]
    big_s = f"camber-dash-{tmp_path.name}"[:60]
    marker = tmp_path / "exit-code"
    big_marker = tmp_path / "dash-exit-code"
    runs = tmp_path / "runs"
    cmd = (f"cd {tmp_path} && env -u COLUMNS -u LINES {sys.executable} -m camber.host.cli demo "
           f"--time-scale 0.2 --dir {runs}; echo $? > {marker}; sleep 60")
    tmux("new-session", "-d", "-s", small_s, "-x", "80", "-y", "24", cmd)
    try:
        small = wait_all(small_s, (*PANELS, *KEYS_SHOWN, "connected", "printing", "Hotend", "Bed",
                                   "°C", "camber-demo-dome.stl", "elapsed", "left", "filament"),
                         (r"layer \d+ of \d+  top",  # the preview's caption
                          r"\d+%",  # the progress bar's percentage
                          r"[\u2801-\u28ff]"),  # the braille layer preview
                         90)
        (tmp_path / "capture-80x24.txt").write_text(small)
        lines = small.splitlines()
        assert len(lines) <= 24 and all(len(line) <= 80 for line in lines)

        # A second dashboard on the same daemon, in a big terminal.
        port = re.search(r"127\.0\.0\.1:(\d+)", small)
        assert port, small
        key = re.search(r"key: (\S+)", next(runs.glob("*/camber.yaml")).read_text())
        assert key
        dash = (f"env -u COLUMNS -u LINES {sys.executable} -m camber.host.cli dashboard "
                f"--url http://127.0.0.1:{port.group(1)} --key {key.group(1)}; "
                f"echo $? > {big_marker}; sleep 60")
        tmux("new-session", "-d", "-s", big_s, "-x", "160", "-y", "48", dash)
        big = wait_all(big_s, (*PANELS, *KEYS_SHOWN, "127.0.0.1:", "side (x-z", "printing"),
                       (r"layer \d+ of \d+  top",), 60)
        (tmp_path / "capture-160x48.txt").write_text(big)
        assert max(len(line) for line in big.splitlines()) >= 150, big  # it uses the width
        tmux("send-keys", "-t", big_s, "q")
        _wait_file(big_marker, 20)
        assert big_marker.read_text().strip() == "0"
        # Closing that dashboard did not stop or pause the print.
        time.sleep(1.0)
        req = urllib.request.Request(f"http://127.0.0.1:{port.group(1)}/api/jobs",
                                     headers={"X-Api-Key": key.group(1)})
        with urllib.request.urlopen(req, timeout=10) as resp:
            jobs = json.loads(resp.read())["jobs"]
        assert [j["state"] for j in jobs] in (["printing"], ["done"]), jobs

        tmux("send-keys", "-t", small_s, "q")
        _wait_file(marker, 40)
        assert marker.read_text().strip() == "0"
    finally:
        for s in (small_s, big_s):
            end_session(s)


def _wait_file(path: Path, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not path.exists():
        time.sleep(0.3)
    assert path.exists(), f"{path.name} never written"


def test_closing_the_terminal_ends_the_demo_and_its_children(tmp_path: Path) -> None:
    """The interactive demo gets SIGHUP when its terminal goes away: the daemon and the
    simulator (a child of the daemon) end with it."""
    if shutil.which("tmux") is None:
        pytest.skip("tmux is not installed (apt-get install tmux)")
    session = f"camber-hup-{tmp_path.name}"[:60]
    runs = tmp_path / "runs"
    cmd = (f"cd {tmp_path} && env -u COLUMNS -u LINES {sys.executable} -m camber.host.cli demo "
           f"--time-scale 1 --dir {runs}")
    tmux("new-session", "-d", "-s", session, "-x", "80", "-y", "24", cmd)
    try:
        wait_for(session, r"printer (idle|printing)", 60)
        info = json.loads(next(runs.glob("*/data/daemon.json")).read_text())
        daemon = int(info["pid"])
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(tree(daemon)) < 2:
            time.sleep(0.2)
        children = tree(daemon)
        assert len(children) >= 2, children  # the daemon and its simulator
    finally:
        end_session(session)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and alive(children):
        time.sleep(0.3)
    assert not alive(children), "the daemon or simulator outlived the closed terminal"
