"""The daemon's local API over HTTP and WebSocket, on a real `camber serve` with a real
simulator: the key check, the OctoPrint upload call (urllib and curl), jobs (add, list, move,
cancel, preview), printer control, the console and the event stream."""

from __future__ import annotations

import asyncio
import json
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from simproc import SimProc
from test_daemon_e2e import FAST_INBOX, Serve, box_stl, multipart


@pytest.fixture
def daemon(tmp_path: Path) -> Any:
    """A daemon that waits for confirmation before each job, on a slowish simulator."""
    with SimProc("marlin", tmp_path, time_scale=0.02) as sim:
        d = Serve(tmp_path, "--printer", sim.port, "--key", "secret-key-123",
                  config=FAST_INBOX + "jobs: {require_confirmation: true}\n")
        d.sim = sim  # type: ignore[attr-defined]
        try:
            yield d
        finally:
            d.stop()


ENDPOINTS = [("GET", "/api/status"), ("GET", "/api/jobs"), ("POST", "/api/jobs"),
             ("POST", "/api/jobs/1/cancel"), ("POST", "/api/jobs/1/move"),
             ("GET", "/api/jobs/1/preview?layer=0"), ("POST", "/api/printer/pause"),
             ("POST", "/api/printer/command"), ("GET", "/api/ws"), ("GET", "/api/version"),
             ("POST", "/api/files/local"), ("GET", "/api/files")]


def test_key_required_everywhere(daemon: Serve) -> None:
    for method, path in ENDPOINTS:
        for key in (None, "wrong-key-000"):
            st, body = daemon.request(method, path, key=key, data=b"" if method == "POST"
                                      else None)
            assert st == 401, (method, path, key, st, body)
            assert "key" in body["error"]
    assert daemon.key == "secret-key-123"
    assert daemon.request("GET", "/api/status?key=secret-key-123", key=None)[0] == 200
    st, _ = daemon.request("GET", "/api/status", key=None,
                           headers={"Authorization": "Bearer secret-key-123"})
    assert st == 200


def test_octoprint_upload_queues_a_job(daemon: Serve, tmp_path: Path) -> None:
    st, version = daemon.request("GET", "/api/version")
    assert st == 200 and version["text"].startswith("OctoPrint") and "api" in version
    stl = box_stl(tmp_path / "cube.stl").read_bytes()
    st, body = daemon.upload("/api/files/local", "cube.stl", stl,
                             fields={"select": "true", "print": "false"})
    assert st == 201, body
    assert body["done"] is True and body["files"]["local"]["name"] == "cube.stl"
    jobs = daemon.jobs()
    assert [(j["name"], j["origin"]) for j in jobs] == [("cube.stl", "octoprint")]
    # without the key: refused, and nothing queued
    st, _ = daemon.upload("/api/files/local", "nokey.stl", stl, key=None)
    assert st == 401
    assert len(daemon.jobs()) == 1
    curl = shutil.which("curl")
    if curl is None:
        return  # urllib above made the same calls; curl is a second client when installed
    g = tmp_path / "curl.gcode"
    g.write_text("G28\nG1 X5 F3000\n")
    r = subprocess.run([curl, "-s", "-o", "-", "-w", "\n%{http_code}", "-H",
                        f"X-Api-Key: {daemon.key}", "-F", f"file=@{g}", "-F", "print=true",
                        f"{daemon.url}/api/files/local"], capture_output=True, text=True,
                       timeout=30)
    body_text, code = r.stdout.rsplit("\n", 1)
    assert code == "201" and json.loads(body_text)["files"]["local"]["name"] == "curl.gcode"
    r = subprocess.run([curl, "-s", "-o", "/dev/null", "-w", "%{http_code}", "-F",
                        f"file=@{g}", f"{daemon.url}/api/files/local"],
                       capture_output=True, text=True, timeout=30)
    assert r.stdout in ("401", "403")
    assert [j["name"] for j in daemon.jobs()] == ["cube.stl", "curl.gcode"]


def test_jobs_status_move_cancel_preview(daemon: Serve, tmp_path: Path) -> None:
    stl = box_stl(tmp_path / "p.stl").read_bytes()
    st, body = daemon.request("POST", "/api/jobs", {"file": "x.stl"})
    assert st == 400 and "multipart" in body["error"]
    st, body = daemon.request("POST", "/api/jobs", data=b"--zz\r\ngarbage",
                              headers={"Content-Type": "multipart/form-data; boundary=zz"})
    assert st == 400, body
    st, body = daemon.upload("/api/jobs", "x.stl", b"", fields={"note": "no file part"})
    assert st == 201  # an empty model is a job that fails when sliced, with its reason
    empty_id = body["id"]
    daemon.wait_job(lambda js: any(j["id"] == empty_id and j["state"] == "failed" for j in js))
    assert daemon.request("POST", f"/api/jobs/{empty_id}/cancel")[0] == 409
    ids = []
    for name in ("a.stl", "b.stl", "c.gcode"):
        content = stl if name.endswith(".stl") else b"G28\n;LAYER:0\nG1 X5 Y5 E1 F600\n"
        st, body = daemon.upload("/api/jobs", name, content,
                                 fields={"settings": json.dumps({"perimeters": 1})})
        assert st == 201, body
        ids.append(body["id"])
    daemon.wait_job(lambda js: all(j["state"] == "ready" for j in js if j["id"] in ids))
    st, status = daemon.request("GET", "/api/status")
    assert st == 200 and set(status) == {"printer", "job", "queue", "daemon"}
    assert status["printer"]["connected"] and status["job"] is None
    assert {"version", "uptime_s", "inbox", "data"} <= set(status["daemon"])
    assert [j["id"] for j in status["queue"]] == ids
    job = status["queue"][0]
    for key in ("id", "name", "file", "state", "reason", "created", "started", "finished",
                "settings", "stats", "progress", "layer", "layer_count"):
        assert key in job
    assert job["settings"] == {"perimeters": 1}
    st, body = daemon.request("POST", f"/api/jobs/{ids[2]}/move", {"position": 0})
    assert st == 200 and body["queue"] == [ids[2], ids[0], ids[1]]
    assert daemon.request("POST", f"/api/jobs/{ids[0]}/move", {"pos": 0})[0] == 400
    st, _ = daemon.request("POST", f"/api/jobs/{ids[1]}/cancel")
    assert st == 200
    jobs = {j["id"]: j for j in daemon.jobs()}
    assert jobs[ids[1]]["state"] == "cancelled"
    st, body = daemon.request("POST", f"/api/jobs/{ids[1]}/cancel")
    assert st == 409 and "cancelled" in body["error"]
    st, body = daemon.request("POST", "/api/jobs/999/cancel")
    assert st == 404 and "no job 999" in body["error"]
    assert daemon.request("POST", "/api/jobs/999/move", {"position": 0})[0] == 404
    # preview from the sliced G-code
    st, prev = daemon.request("GET", f"/api/jobs/{ids[0]}/preview?layer=1")
    assert st == 200 and prev["layer"] == 1 and prev["layer_count"] == jobs[ids[0]]["layer_count"]
    assert prev["paths"] and all(len(pt) == 3 for path in prev["paths"] for pt in path)
    st, prev = daemon.request("GET", f"/api/jobs/{ids[2]}/preview?layer=0")
    assert st == 200 and prev["paths"] == [[[0.0, 0.0, 0.0], [5.0, 5.0, 0.0]]]
    assert daemon.request("GET", f"/api/jobs/{ids[0]}/preview?layer=999")[0] == 404
    assert daemon.request("GET", "/api/jobs/999/preview?layer=0")[0] == 404
    assert daemon.request("GET", f"/api/jobs/{ids[0]}/preview?layer=x")[0] == 400
    assert daemon.request("POST", "/api/printer/fly")[0] == 404


def test_prepare_refuses_what_printing_would(daemon: Serve, tmp_path: Path) -> None:
    """Preparation applies the streamer's rules and refuses a profile path, each failing its own
    job with a one-line reason while the good jobs next to them get ready: an 83-character
    command (the printer would refuse it at print time), a `profile` that is a path (upload
    settings or an inbox part.yaml: the daemon must not read any YAML on the host). A
    PrusaSlicer file's `;LAYER_CHANGE` layers are the daemon's and the preview's layer count."""
    from test_daemon_e2e import drop

    secret = tmp_path / "secret.yaml"
    secret.write_text("password: hunter2\n")
    stl = box_stl(tmp_path / "p.stl").read_bytes()
    prusa = (b"G28\nM83\n;LAYER_CHANGE\nG1 Z0.2 F600\nG1 X10 Y10 F6000\nG1 X20 Y10 E0.5\n"
             b";LAYER_CHANGE\nG1 Z0.4\nG1 X20 Y20 E0.5\n;LAYER_CHANGE\nG1 Z0.6\n"
             b"G1 X10 Y20 E0.5\n")
    ids = {}
    for name, content, settings in (
            ("long.gcode", b"G28\nG1 X" + b"1" * 79 + b"\n", None),
            ("etc.stl", stl, {"profile": "/etc/x.yaml"}),
            ("secret.stl", stl, {"profile": str(secret)}),
            ("prusa.gcode", prusa, None),
            ("named.stl", stl, {"profile": "marlin-generic", "perimeters": 1})):
        fields = {"settings": json.dumps(settings)} if settings else {}
        st, body = daemon.upload("/api/jobs", name, content, fields=fields)
        assert st == 201, body
        ids[name] = body["id"]
    drop(daemon.inbox, "climb.stl", stl)
    drop(daemon.inbox, "climb.yaml", b"profile: ../../x.yaml\n")

    def settled(js: list[dict[str, Any]]) -> bool:
        names = {j["name"]: j["state"] for j in js}
        return ({*ids, "climb.stl"} <= set(names)
                and all(names[n] in ("ready", "failed") for n in (*ids, "climb.stl")))

    jobs = {j["name"]: j for j in daemon.wait_job(settled, timeout=120)}
    reasons = {"long.gcode": "line 2: command of 83 characters is longer than",
               "etc.stl": "'/etc/x.yaml' is not a shipped profile name",
               "secret.stl": "is not a shipped profile name",
               "climb.stl": "'../../x.yaml' is not a shipped profile name"}
    for name, part in reasons.items():
        assert jobs[name]["state"] == "failed", (name, jobs[name])
        assert part in jobs[name]["reason"] and "\n" not in jobs[name]["reason"], jobs[name]
        assert "hunter2" not in jobs[name]["reason"] and "password" not in jobs[name]["reason"]
    for name in ("prusa.gcode", "named.stl"):
        assert jobs[name]["state"] == "ready", jobs[name]
    assert jobs["prusa.gcode"]["layer_count"] == 3
    st, prev = daemon.request("GET", f"/api/jobs/{ids['prusa.gcode']}/preview?layer=1")
    assert st == 200 and prev["layer_count"] == 3
    assert prev["paths"] == [[[20.0, 10.0, 0.4], [20.0, 20.0, 0.4]]]
    assert jobs["named.stl"]["layer_count"] == jobs["named.stl"]["stats"]["layers"]


def _slow_gcode(moves: int) -> bytes:
    lines = ["G28", "G90", "M83"]
    for i in range(moves):
        if i % 20 == 0:
            lines.append(f";LAYER:{i // 20}")
        lines.append(f"G1 X{10 + 10 * (i % 2)} Y{10 + i * 0.1:.1f} E0.1 F600")
    return ("\n".join(lines) + "\n").encode()


async def _events(ws: aiohttp.ClientWebSocketResponse, want: Any, timeout: float = 30) -> list[
        dict[str, Any]]:
    got: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = await asyncio.wait_for(ws.receive(), max(0.1, deadline - time.monotonic()))
        if msg.type != aiohttp.WSMsgType.TEXT:
            break
        got.append(json.loads(msg.data))
        if want(got):
            return got
    raise AssertionError(f"events never matched; got types {[e['type'] for e in got][-20:]}")


async def test_websocket_console_start_pause_resume(daemon: Serve) -> None:
    body, ctype = multipart("slow.gcode", _slow_gcode(200), {})  # ~4 s at time scale 0.02
    async with aiohttp.ClientSession() as http:
        with pytest.raises(aiohttp.WSServerHandshakeError) as info:
            await http.ws_connect(f"{daemon.url}/api/ws")
        assert info.value.status == 401
        async with http.ws_connect(f"{daemon.url}/api/ws?key={daemon.key}") as ws:
            first = await _events(ws, lambda es: {"state", "queue"} <= {e["type"] for e in es})
            assert all({"type", "data", "time"} <= set(e) for e in first)
            # the console round trip: M105's reply comes back as a console event
            hdr = {"X-Api-Key": daemon.key}
            async with http.post(f"{daemon.url}/api/printer/command", json={"command": "M105"},
                                 headers=hdr) as r:
                assert r.status == 200 and (await r.json()) == {"ok": True}
            await _events(ws, lambda es: any(e["type"] == "console" and "T:" in json.dumps(
                e["data"]) for e in es))
            async with http.post(f"{daemon.url}/api/printer/command",
                                 json={"command": "M105\nM112"}, headers=hdr) as r:
                assert r.status == 400
            async with http.post(f"{daemon.url}/api/jobs", data=body,
                                 headers={**hdr, "Content-Type": ctype}) as r:
                assert r.status == 201
                job_id = (await r.json())["id"]
            await _events(ws, lambda es: any(e["type"] == "job" and e["data"]["id"] == job_id
                                             and e["data"]["state"] == "ready" for e in es))
            await asyncio.sleep(0.5)
            assert daemon.jobs()[0]["state"] == "ready"  # waits for the confirmation
            async with http.post(f"{daemon.url}/api/printer/start_next", headers=hdr) as r:
                assert r.status == 200
            await _events(ws, lambda es: any(e["type"] == "progress" for e in es))
            async with http.post(f"{daemon.url}/api/printer/pause", headers=hdr) as r:
                assert r.status == 200
            await _events(ws, lambda es: any(e["type"] == "state" and e["data"].get("state")
                                             == "paused" for e in es))
            sim: SimProc = daemon.sim  # type: ignore[attr-defined]
            n_paused = len(sim.commands())
            await asyncio.sleep(1.0)
            _, status = daemon.request("GET", "/api/status")
            assert status["printer"]["state"] == "paused"
            assert status["job"]["id"] == job_id and status["job"]["state"] == "paused"
            assert len(sim.commands()) - n_paused < 40  # no more job lines once drained
            async with http.post(f"{daemon.url}/api/printer/resume", headers=hdr) as r:
                assert r.status == 200
            done = await _events(ws, lambda es: any(
                e["type"] == "job" and e["data"]["id"] == job_id and e["data"]["state"]
                in ("done", "failed") for e in es), timeout=60)
            final = [e for e in done if e["type"] == "job" and e["data"]["id"] == job_id][-1]
            assert final["data"]["state"] == "done", final
            _, full = daemon.request("GET", f"/api/jobs/{job_id}")
            assert [h["state"] for h in full["history"]] == [
                "queued", "slicing", "ready", "printing", "paused", "printing", "done"]


def test_cancel_printing_job_and_emergency_stop(daemon: Serve) -> None:
    """Cancel mid-print ends the job `cancelled` (the printer stays usable); the next job
    starts on confirmation and emergency stop fails it with a reason."""
    ids = []
    for name in ("one.gcode", "two.gcode"):
        st, body = daemon.upload("/api/jobs", name, _slow_gcode(300))
        assert st == 201
        ids.append(body["id"])
    daemon.wait_job(lambda js: all(j["state"] == "ready" for j in js))
    assert daemon.request("POST", "/api/printer/start_next")[0] == 200
    daemon.wait_job(lambda js: js[0]["id"] == ids[0] and js[0]["state"] == "printing")
    _, status = daemon.request("GET", "/api/status")
    assert status["job"]["id"] == ids[0] and [j["id"] for j in status["queue"]] == [ids[1]]
    assert daemon.request("POST", f"/api/jobs/{ids[0]}/cancel")[0] == 200
    jobs = daemon.wait_job(lambda js: any(j["id"] == ids[0] and j["state"] != "printing"
                                          for j in js))
    one = next(j for j in jobs if j["id"] == ids[0])
    assert one["state"] == "cancelled", one
    time.sleep(0.5)
    assert next(j for j in daemon.jobs() if j["id"] == ids[1])["state"] == "ready"
    assert daemon.request("POST", "/api/printer/start_next")[0] == 200
    daemon.wait_job(lambda js: any(j["id"] == ids[1] and j["state"] == "printing" for j in js))
    assert daemon.request("POST", "/api/printer/emergency_stop")[0] == 200
    jobs = daemon.wait_job(lambda js: any(j["id"] == ids[1] and j["state"] not in
                                          ("printing", "paused") for j in js))
    two = next(j for j in jobs if j["id"] == ids[1])
    assert two["state"] == "failed" and two["reason"], two
