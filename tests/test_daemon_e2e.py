"""The daemon end to end: the real `camber serve` process against the real `camber sim marlin`,
over the inbox folder and HTTP. No mocks.

1. A model with a part.yaml dropped into the inbox is sliced, checked, printed (the simulator
   executed exactly the G-code's commands, host status queries aside) and moved to done/; the
   history is in the database.
2. Broken and malicious input (garbage STL, half-written STL, a bad part.yaml, an unknown key, a
   file that is not a model, a symlink, traversal names, an oversized upload) each fail alone with
   a reason while a good job still prints.
3. SIGKILL mid-print, restart: the queue is intact, the job is reported `interrupted`, and a file
   the daemon had moved but not recorded is re-taken.
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from simproc import SimProc

from camber.host.jobs import JobStore

# Commands the host may add to a job: status queries, messages and the link's own handshake.
HOST_ADDED = {"M105", "M110", "M114", "M115", "M155", "M117", "M73", "M113", "M111"}


class Serve:
    """A running `camber serve` subprocess (reads its start-up line for url, key, inbox)."""

    def __init__(self, tmp: Path, *args: str, config: str | None = None,
                 name: str = "serve") -> None:
        self.tmp = tmp
        self.data = tmp / "data"
        cmd = [sys.executable, "-m", "camber.host.cli", "serve", "--data", str(self.data),
               "--api", "127.0.0.1:0", *args]
        if config is not None:
            cfg = tmp / f"{name}.yaml"
            cfg.write_text(config, encoding="utf-8")
            cmd += ["--config", str(cfg)]
        self.stderr_path = tmp / f"{name}.stderr"
        self._err = self.stderr_path.open("w")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._err, text=True,
                                     env=env, stdin=subprocess.DEVNULL)
        self.fields = self._startup_line()
        self.url = self.fields["api"]
        self.key = self.fields["key"]
        self.inbox = Path(self.fields["inbox"])

    def _startup_line(self, timeout: float = 60.0) -> dict[str, str]:
        assert self.proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                if sel.select(timeout=0.2):
                    line = self.proc.stdout.readline()
                    if not line:
                        break
                    if line.startswith("camber serve:"):
                        return dict(f.split("=", 1) for f in line.split()[2:] if "=" in f)
                if self.proc.poll() is not None:
                    break
        finally:
            sel.close()
        self.kill()
        raise AssertionError(f"camber serve did not start: {self.stderr()}")

    def stderr(self) -> str:
        """The daemon's log so far."""
        self._err.flush()
        return self.stderr_path.read_text(errors="replace")

    def request(self, method: str, path: str, body: Any = None, key: str | None = "default",
                headers: dict[str, str] | None = None,
                data: bytes | None = None) -> tuple[int, Any]:
        """One HTTP call; returns (status, JSON body or text)."""
        hdrs = dict(headers or {})
        if key == "default":
            key = self.key
        if key is not None:
            hdrs["X-Api-Key"] = key
        if body is not None:
            data = json.dumps(body).encode()
            hdrs["Content-Type"] = "application/json"
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=hdrs)
        try:
            with urllib.request.urlopen(req, timeout=30) as resp:
                status, raw = resp.status, resp.read()
        except urllib.error.HTTPError as err:
            status, raw = err.code, err.read()
        try:
            return status, json.loads(raw.decode())
        except ValueError:
            return status, raw.decode(errors="replace")

    def upload(self, path: str, filename: str, content: bytes, key: str | None = "default",
               fields: dict[str, str] | None = None) -> tuple[int, Any]:
        """A multipart upload (`file` plus `fields`)."""
        body, ctype = multipart(filename, content, fields or {})
        return self.request("POST", path, key=key, data=body,
                            headers={"Content-Type": ctype})

    def jobs(self) -> list[dict[str, Any]]:
        """GET /api/jobs."""
        status, data = self.request("GET", "/api/jobs")
        assert status == 200, data
        return list(data["jobs"])

    def wait_job(self, pred: Any, timeout: float = 90.0) -> list[dict[str, Any]]:
        """Poll the jobs until `pred(jobs)` holds."""
        deadline = time.monotonic() + timeout
        jobs: list[dict[str, Any]] = []
        while time.monotonic() < deadline:
            jobs = self.jobs()
            if pred(jobs):
                return jobs
            if self.proc.poll() is not None:
                raise AssertionError(f"the daemon exited: {self.stderr()[-2000:]}")
            time.sleep(0.2)
        seen = [(j["id"], j["name"], j["state"], j["reason"]) for j in jobs]
        raise AssertionError(f"jobs never matched: {seen}")

    def stop(self) -> int:
        """SIGTERM and wait; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        if self.proc.stdout:
            self.proc.stdout.close()
        self._err.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL at once."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        if self.proc.stdout:
            self.proc.stdout.close()
        if not self._err.closed:
            self._err.close()


def multipart(filename: str, content: bytes, fields: dict[str, str]) -> tuple[bytes, str]:
    """Encode a multipart/form-data body with one `file` part."""
    boundary = uuid.uuid4().hex
    out = b""
    for k, v in fields.items():
        out += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"\r\n\r\n"
                f"{v}\r\n").encode()
    out += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
            f"filename=\"{filename}\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode()
    out += content + f"\r\n--{boundary}--\r\n".encode()
    return out, f"multipart/form-data; boundary={boundary}"


@pytest.fixture
def serve_factory(tmp_path: Path) -> Iterator[Any]:
    """Start daemons; every one is stopped (or killed) at the end of the test."""
    started: list[Serve] = []

    def make(*args: str, config: str | None = None) -> Serve:
        s = Serve(tmp_path, *args, config=config, name=f"serve{len(started)}")
        started.append(s)
        return s

    yield make
    for s in started:
        try:
            s.stop()
        except Exception:
            s.kill()


def box_stl(path: Path, size: tuple[float, float, float] = (10, 10, 1.2)) -> Path:
    """A small box model (few layers: quick to slice and print)."""
    import trimesh

    trimesh.creation.box(size).export(path)
    return path


def drop(inbox: Path, name: str, content: bytes) -> Path:
    """Put a complete file into the inbox the safe way (write aside, rename in)."""
    staging = inbox.parent / f".staging-{name}"
    staging.write_bytes(content)
    os.replace(staging, inbox / name)
    return inbox / name


def gcode_commands(path: Path) -> list[str]:
    """The commands of a G-code file as the firmware runs them (comments stripped)."""
    out = []
    for line in path.read_text().splitlines():
        cmd = line.split(";", 1)[0].strip()
        if cmd:
            out.append(cmd)
    return out


def _code(cmd: str) -> str:
    return cmd.split()[0].upper()


FAST_INBOX = "inbox: {stable_s: 0.3, sidecar_wait_s: 0.5, orphan_sidecar_s: 3, poll_s: 0.2}\n"


def test_inbox_model_sliced_checked_printed(tmp_path: Path, serve_factory: Any) -> None:
    with SimProc("marlin", tmp_path) as sim:
        d = serve_factory("--printer", sim.port, config=FAST_INBOX)
        stl = box_stl(tmp_path / "box.stl").read_bytes()
        # the sidecar comes after the model: the model waits for it
        drop(d.inbox, "part.stl", stl)
        time.sleep(0.2)
        drop(d.inbox, "part.yaml", b"surface: quadratic:A=0.005,B=0.005\nperimeters: 1\n"
                                   b"infill: 0.3\nlayer_height: 0.25\n")
        jobs = d.wait_job(lambda js: js and js[0]["state"] in ("done", "failed"))
        job = jobs[0]
        assert job["state"] == "done", job
        assert job["settings"] == {"surface": "quadratic:A=0.005,B=0.005", "perimeters": 1,
                                   "infill": 0.3, "layer_height": 0.25}
        assert job["stats"]["layers"] >= 4 and job["stats"]["violations"] == 0
        assert job["progress"] == 1.0 and job["started"] <= job["finished"]
        # moved to done/ under the names they came with
        assert (d.inbox / "done" / "part.stl").read_bytes() == stl
        assert (d.inbox / "done" / "part.yaml").is_file()
        assert list((d.inbox / "processing").iterdir()) == []
        # the simulator executed exactly the G-code's commands, host status queries aside
        gcode = Path(d.data / "gcode" / f"{job['id']}.gcode")
        expected = gcode_commands(gcode)
        assert ";LAYER:" in gcode.read_text()
        executed = [c for c in sim.commands() if _code(c) not in HOST_ADDED]
        assert executed == [c for c in expected if _code(c) not in HOST_ADDED]
        assert len(executed) > 500
        # history in the database (read while the daemon runs; WAL allows it)
        store = JobStore(d.data / "jobs.sqlite3", readonly=True)
        states = [h["state"] for h in store.history(job["id"])]
        store.close()
        assert states == ["queued", "slicing", "ready", "printing", "done"]
        # `camber jobs` from the running daemon, then from the database when it is down
        r = subprocess.run([sys.executable, "-m", "camber.host.cli", "jobs", "--json",
                            "--data", str(d.data)], capture_output=True, text=True, timeout=60)
        out = json.loads(r.stdout)
        assert out["source"].startswith("daemon") and out["jobs"][0]["state"] == "done"
        # `camber jobs --add` queues a file on the running daemon; a bad cancel says why
        g = tmp_path / "cli.gcode"
        g.write_text("G28\nG1 X3 Y3 F3000\n")
        r = subprocess.run([sys.executable, "-m", "camber.host.cli", "jobs", "--data",
                            str(d.data), "--add", str(g)], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0 and "queued" in r.stdout, r.stderr
        d.wait_job(lambda js: any(j["name"] == "cli.gcode" and j["origin"] == "cli"
                                  and j["state"] == "done" for j in js))
        r = subprocess.run([sys.executable, "-m", "camber.host.cli", "jobs", "--data",
                            str(d.data), "--cancel", "999"], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2 and "no job 999" in r.stderr
        assert d.stop() == 0
        r = subprocess.run([sys.executable, "-m", "camber.host.cli", "jobs",
                            "--data", str(d.data)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "daemon down" in r.stdout and "part.stl" in r.stdout
        assert "done" in r.stdout


def test_bad_input_fails_alone_good_job_prints(tmp_path: Path, serve_factory: Any) -> None:
    d = serve_factory("--printer", "sim", config=FAST_INBOX + "api: {max_upload_mb: 0.2}\n")
    assert "sim_log" in d.fields
    good = box_stl(tmp_path / "good.stl").read_bytes()
    drop(d.inbox, "garbage.stl", os.urandom(3000))
    half = b"solid half\nfacet normal 0 0 1\n outer loop\n  vertex 0 0 0\n  vertex 1 0"
    (d.inbox / "half.stl").write_bytes(half)  # written in place, then the writer died
    drop(d.inbox, "badyaml.stl", good)
    drop(d.inbox, "badyaml.yaml", b"surface: [quadratic\n")
    drop(d.inbox, "unknown.stl", good)
    drop(d.inbox, "unknown.yaml", b"colour: red\n")
    drop(d.inbox, "evil.yaml", b"!!python/object/apply:os.system ['touch /tmp/pwned']\n")
    drop(d.inbox, "evil.stl", good)
    drop(d.inbox, "notes.txt", b"hello")
    drop(d.inbox, "steep.stl", box_stl(tmp_path / "steep.stl", (8, 8, 1)).read_bytes())
    drop(d.inbox, "steep.yaml", b"surface: quadratic:A=0.2,B=0.2\nlayer_height: 0.3\n")
    (d.inbox / "link.stl").symlink_to("/etc/passwd")
    (d.inbox / "still-writing.stl.part").write_bytes(b"partial")
    drop(d.inbox, "good.stl", good)
    # a file written in place, slowly: not taken while it grows (stable_s is 0.3 s), so it
    # slices whole once the writer is done
    with (d.inbox / "slow.stl").open("wb") as f:
        for i in range(0, len(good), len(good) // 4 + 1):
            f.write(good[i:i + len(good) // 4 + 1])
            f.flush()
            time.sleep(0.15)
    # uploads: traversal names are cleaned (nothing lands outside the data folder), an
    # oversized upload is refused with 413 and leaves nothing behind
    st, body = d.upload("/api/jobs", "../../../escape.gcode", b"G28\nG1 X5 Y5 F3000\n")
    assert st == 201, body
    traversal_id = body["id"]
    st, body = d.upload("/api/jobs", "..\\..\\win.gcode", b"G28\n")
    assert st == 201, body
    st, body = d.upload("/api/jobs", "../..", b"G28\n")
    assert st == 400 and "unusable file name" in body["error"]
    st, body = d.upload("/api/jobs", "big.stl", b"x" * 400_000)
    assert st == 413, body
    # the same without a Content-Length (chunked): cut off while streaming
    big, ctype = multipart("big2.stl", b"x" * 400_000, {})
    chunks = iter([big[i:i + 8192] for i in range(0, len(big), 8192)])
    st, body = d.request("POST", "/api/jobs", data=chunks,  # type: ignore[arg-type]
                         headers={"Content-Type": ctype})
    assert st == 413, body
    st, body = d.upload("/api/jobs", "x.stl", good, fields={"settings": "{not json"})
    assert st == 400 and "settings" in body["error"]
    st, body = d.upload("/api/jobs", "x.stl", good, fields={"settings": '{"infill": 7}'})
    assert st == 400 and "infill" in body["error"]
    st, body = d.upload("/api/jobs", "tool.exe", b"MZ\x90\x00")
    assert st == 415 and "not a model" in body["error"]
    st, body = d.upload("/api/jobs", "binary.gcode", b"\x00\x01\x02\xff" * 100)
    assert st == 201
    binary_id = body["id"]

    def settled(js: list[dict[str, Any]]) -> bool:
        names = {j["name"]: j["state"] for j in js}
        want = {"garbage.stl", "half.stl", "badyaml.stl", "unknown.stl", "evil.stl",
                "notes.txt", "link.stl", "good.stl", "slow.stl", "escape.gcode", "win.gcode",
                "steep.stl",
                "binary.gcode", "tool.exe"}
        return want <= set(names) and all(
            j["state"] in ("done", "failed") for j in js if j["name"] in want)

    jobs = {j["name"]: j for j in d.wait_job(settled, timeout=120)}
    assert not Path("/tmp/pwned").exists()
    assert jobs["good.stl"]["state"] == "done", jobs["good.stl"]
    assert jobs["slow.stl"]["state"] == "done", jobs["slow.stl"]
    assert not any(n.startswith("big") for n in jobs)  # refused uploads leave no job
    reasons = {
        "garbage.stl": "garbage.stl",
        "half.stl": "half.stl",
        "badyaml.stl": "badyaml.yaml: not valid YAML at line",
        "unknown.stl": "unknown.yaml: colour: unknown key",
        "evil.stl": "evil.yaml: not valid YAML",
        "notes.txt": "not a model or G-code",
        "link.stl": "symbolic link",
        "binary.gcode": "not ASCII",
        "steep.stl": "not printable: layer",
        "tool.exe": "not a model",
    }
    for name, part in reasons.items():
        assert jobs[name]["state"] == "failed", (name, jobs[name])
        assert part in jobs[name]["reason"], (name, jobs[name]["reason"])
        assert "\n" not in jobs[name]["reason"]
    for name in ("garbage.stl", "half.stl", "badyaml.stl", "unknown.stl", "notes.txt"):
        reason_file = d.inbox / "failed" / f"{name}.reason.txt"
        assert reason_file.read_text().strip() == jobs[name]["reason"]
        assert (d.inbox / "failed" / name).exists()
    assert (d.inbox / "failed" / "badyaml.yaml").exists()
    assert (d.inbox / "done" / "good.stl").read_bytes() == good
    assert (d.inbox / "still-writing.stl.part").exists()  # left alone
    # the traversal uploads landed inside the uploads folder under a clean name
    for j in (jobs["escape.gcode"], jobs["win.gcode"]):
        assert j["state"] == "done", j
        assert Path(j["file"]).parent == d.data / "uploads"
    assert not (tmp_path / "escape.gcode").exists()
    assert traversal_id != binary_id
    assert not list((d.data / "uploads").glob(".upload-*"))  # no half uploads left
    st, status = d.request("GET", "/api/status")
    assert st == 200 and status["printer"]["connected"]


def _slow_gcode(moves: int) -> bytes:
    """A G-code job whose moves take simulated time (1 s each at F600 over 10 mm)."""
    lines = ["G28", "G90", "M83"]
    for i in range(moves):
        lines.append(f"G1 X{10 + 10 * (i % 2)} Y{10 + i * 0.1:.1f} F600")
    return ("\n".join(lines) + "\n").encode()


def test_sigkill_mid_print_restart_reports_interrupted(tmp_path: Path,
                                                       serve_factory: Any) -> None:
    config = FAST_INBOX + "jobs: {require_confirmation: true}\n"
    with SimProc("marlin", tmp_path, time_scale=0.05) as sim:
        d = serve_factory("--printer", sim.port, config=config)
        st, a = d.upload("/api/jobs", "long.gcode", _slow_gcode(400))  # ~20 s scaled
        assert st == 201
        st, b = d.upload("/api/jobs", "second.gcode", b"G28\nG1 X1 F600\n")
        st, c = d.upload("/api/jobs", "third.gcode", b"G28\nG1 X2 F600\n")
        d.wait_job(lambda js: all(j["state"] == "ready" for j in js))
        assert d.request("POST", f"/api/jobs/{c['id']}/move", {"position": 1})[0] == 200
        assert d.request("POST", "/api/printer/start_next")[0] == 200
        d.wait_job(lambda js: any(j["state"] == "printing" for j in js))
        sim.wait_for(lambda recs: sum(r["cmd"].startswith("G1 X") for r in recs) >= 5,
                     timeout=30)
        before = {j["id"]: j for j in d.jobs()}
        d.kill()
        # as if the daemon had died while taking a file: moved, not yet recorded
        (d.inbox / "processing" / "orphan.gcode").write_text("G28\n")
        d2 = serve_factory("--printer", sim.port, config=config)
        jobs = {j["id"]: j for j in d2.jobs()}
        assert jobs[a["id"]]["state"] == "interrupted"
        assert "stopped while this job was printing" in jobs[a["id"]]["reason"]
        for jid in (b["id"], c["id"]):
            assert jobs[jid]["state"] == "ready" and jobs[jid]["name"] == before[jid]["name"]
        queue = [j["id"] for j in d2.request("GET", "/api/status")[1]["queue"]]
        assert queue[:2] == [c["id"], b["id"]]  # the order survived the crash
        d2.wait_job(lambda js: any(j["name"] == "orphan.gcode" and j["state"] == "ready"
                                   for j in js))
        # printing goes on after the restart: the next confirmed job prints
        assert d2.request("POST", "/api/printer/start_next")[0] == 200
        d2.wait_job(lambda js: any(j["id"] == c["id"] and j["state"] == "done" for j in js))
        assert d2.stop() == 0


def _job_lines(sim: SimProc) -> list[str]:
    return [c for c in sim.commands() if _code(c) not in HOST_ADDED]


@pytest.mark.parametrize("mode", ["pause", "finish"])
def test_sigterm_mid_print(tmp_path: Path, serve_factory: Any, mode: str) -> None:
    """SIGTERM while printing: `pause` stops feeding after whole lines and exits; `finish`
    lets the job end first. Either way the exit is clean (0) and the database says why."""
    config = FAST_INBOX + f"jobs: {{on_shutdown: {mode}}}\n"
    gcode = _slow_gcode(120 if mode == "finish" else 400)  # 6 s / 20 s at time scale 0.05
    with SimProc("marlin", tmp_path, time_scale=0.05) as sim:
        d = serve_factory("--printer", sim.port, config=config)
        st, body = d.upload("/api/jobs", "slow.gcode", gcode)
        assert st == 201
        d.wait_job(lambda js: js[0]["state"] == "printing")
        sim.wait_for(lambda recs: sum(r["cmd"].startswith("G1 X") for r in recs) >= 5,
                     timeout=30)
        d.proc.send_signal(signal.SIGTERM)
        assert d.proc.wait(60) == 0
        store = JobStore(d.data / "jobs.sqlite3", readonly=True)
        job = store.get(body["id"])
        store.close()
        expected = [c for c in gcode.decode().splitlines() if c]
        executed = _job_lines(sim)
        if mode == "finish":
            assert job.state == "done", job
            assert executed == [c for c in expected if _code(c) not in HOST_ADDED]
        else:
            assert job.state == "interrupted" and "paused" in job.reason, job
            k = 0
            while k < min(len(executed), len(expected)) and executed[k] == expected[k]:
                k += 1
            assert 5 <= k < len(expected)  # a prefix of the job, line by whole line
            assert len(executed) - k <= 10  # then only the pause's own moves (head lifted)
            assert "shutting down" in d.stderr() and "stopped" in d.stderr()


def test_no_printer_daemon_stays_up(tmp_path: Path, serve_factory: Any) -> None:
    """A printer that is not there: the daemon starts, says so, queues and prepares jobs, and
    answers printer requests with a reason instead of dying."""
    d = serve_factory("--printer", str(tmp_path / "no-such-tty"), config=FAST_INBOX)
    st, _ = d.upload("/api/jobs", "wait.gcode", b"G28\n")
    assert st == 201
    d.wait_job(lambda js: js[0]["state"] == "ready")
    st, status = d.request("GET", "/api/status")
    assert st == 200 and status["printer"]["connected"] is False
    st, err = d.request("POST", "/api/printer/connect")
    assert st == 409 and "cannot connect" in err["error"]
    st, err = d.request("POST", "/api/printer/command", {"command": "M105"})
    assert st == 409 and "not connected" in err["error"]
    time.sleep(0.5)
    assert d.jobs()[0]["state"] == "ready" and d.proc.poll() is None
    assert "cannot connect" in d.stderr()
    assert (d.data / "camber.log").read_text().count("cannot connect") >= 1


def test_serve_refuses_bad_flags(tmp_path: Path) -> None:
    """One-line errors, exit 2: a bad --api, an unknown profile, a busy port."""
    import socket

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "camber.host.cli", "serve", "--data",
                               str(tmp_path / "d"), *args], capture_output=True, text=True,
                              timeout=60)

    r = run("--api", "localhost")
    assert r.returncode == 2 and "api.listen" in r.stderr and len(r.stderr.splitlines()) == 1
    r = run("--profile", "no-such-printer")
    assert r.returncode == 2 and "unknown profile" in r.stderr
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    r = subprocess.run([sys.executable, "-m", "camber.host.cli", "serve", "--data",
                        str(blocker / "data"), "--printer", "sim"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "cannot use this folder" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = run("--printer", str(tmp_path / "none"), "--api", f"127.0.0.1:{port}")
    assert r.returncode == 2 and "cannot listen" in r.stderr, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: api.listen: cannot listen")


def _gone(pid: int, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:
            with open(f"/proc/{pid}/stat") as f:  # a zombie until init reaps it
                if f.read().split(") ", 1)[1].startswith("Z"):
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_own_simulator_ends_with_the_daemon(tmp_path: Path, serve_factory: Any,
                                            how: signal.Signals) -> None:
    """`--printer sim`: the simulator the daemon started ends with it, on Ctrl-C (SIGINT, a
    clean stop) and even on SIGKILL."""
    d = serve_factory("--printer", "sim", config=FAST_INBOX)
    sim_pid = int(d.fields["sim_pid"])
    assert not _gone(sim_pid, timeout=0.1)
    d.proc.send_signal(how)
    code = d.proc.wait(30)
    assert code == (0 if how == signal.SIGINT else -signal.SIGKILL)
    assert _gone(sim_pid)


def test_printer_lost_mid_job_then_back(tmp_path: Path, serve_factory: Any) -> None:
    """The printer's port vanishes mid-print: that job fails with the reason, the daemon stays
    up, and when the printer is back the next job prints."""
    sim = SimProc("marlin", tmp_path, time_scale=0.05)
    try:
        d = serve_factory("--printer", sim.port, config=FAST_INBOX)
        st, a = d.upload("/api/jobs", "lost.gcode", _slow_gcode(400))
        assert st == 201
        d.wait_job(lambda js: js[0]["id"] == a["id"] and js[0]["state"] == "printing")
        st, b = d.upload("/api/jobs", "after.gcode", b"G28\nG1 X5 Y5 F3000\n")
        sim.wait_for(lambda recs: sum(r["cmd"].startswith("G1 X") for r in recs) >= 3,
                     timeout=30)
    finally:
        sim.kill()  # the printer goes away (the pty closes)
    jobs = d.wait_job(lambda js: any(j["id"] == a["id"] and j["state"] == "failed"
                                     for j in js))
    lost = next(j for j in jobs if j["id"] == a["id"])
    assert lost["reason"], lost
    assert next(j for j in jobs if j["id"] == b["id"])["state"] == "ready"
    assert d.request("GET", "/api/status")[0] == 200 and d.proc.poll() is None
    with SimProc("marlin", tmp_path) as back:  # same link path: the printer is back
        assert back.port == sim.port
        d.wait_job(lambda js: any(j["id"] == b["id"] and j["state"] == "done" for j in js),
                   timeout=60)
        assert "G1 X5 Y5 F3000" in back.commands()
