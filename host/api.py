"""The daemon's local HTTP + WebSocket API (aiohttp), as in DEVELOPING.md "Daemon API contract".

Every call needs the key (`X-Api-Key: KEY`, or `?key=KEY` / `?apikey=KEY`, or
`Authorization: Bearer KEY`); 401 otherwise. Uploads are streamed to the data folder with a size
limit (413 beyond it) under a cleaned name that cannot leave the folder. The OctoPrint calls that
slicers use to upload (`GET /api/version`, `POST /api/files/local`) queue a job as well.

Errors are JSON `{"error": "..."}` with a 4xx status.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import logging
import os
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from aiohttp import BodyPartReader, WSMsgType, web
from aiohttp.http_exceptions import HttpProcessingError

from .errors import CamberError
from .inbox import GCODE_SUFFIXES, MODEL_SUFFIXES, unique_path
from .jobs import JobStoreError, NoSuchJob

if TYPE_CHECKING:
    from .daemon import Daemon

log = logging.getLogger("camber.api")

OCTOPRINT_VERSION = "1.10.0"  # the OctoPrint API level we mimic for slicers' upload dialogs
_DAEMON: web.AppKey[Daemon] = web.AppKey("daemon")
_UNSAFE = re.compile(r"[^A-Za-z0-9._ +()-]")


def safe_name(raw: str | None) -> str:
    """A file name that cannot leave its folder: the last path part of `raw` (either slash),
    without control or odd characters, without leading dots; CamberError when nothing is left."""
    name = (raw or "").replace("\\", "/").split("/")[-1]
    name = _UNSAFE.sub("_", name).strip().lstrip(".").strip()
    if not name or name in (".", ".."):
        raise CamberError(f"unusable file name {raw!r}")
    return name[:200]


def _error(status: int, message: str, **extra: Any) -> web.Response:
    return web.json_response({"error": message, **extra}, status=status)


def _key_of(request: web.Request) -> str | None:
    key = request.headers.get("X-Api-Key")
    if key:
        return key
    auth = request.headers.get("Authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    return request.query.get("key") or request.query.get("apikey")


@web.middleware
async def _auth(request: web.Request, handler: Any) -> web.StreamResponse:
    daemon = request.app[_DAEMON]
    given = _key_of(request)
    if given is None or not hmac.compare_digest(given.encode(), daemon.api_key.encode()):
        return _error(401, "missing or wrong API key (send X-Api-Key)")
    try:
        response: web.StreamResponse = await handler(request)
        return response
    except web.HTTPException:
        raise
    except NoSuchJob as err:
        return _error(404, str(err))
    except (CamberError, JobStoreError) as err:
        return _error(409 if isinstance(err, JobStoreError) else 400, str(err))
    except Exception as err:  # a bug answers 500 with a reason; the daemon goes on
        log.exception("api: %s %s failed", request.method, request.path)
        return _error(500, f"internal error: {err.__class__.__name__}: {err}")


async def _receive_upload(request: web.Request) -> tuple[Path, str, dict[str, str]]:
    """Stream a multipart upload's `file` to the uploads folder; returns (temp path, the name
    the client gave, the other form fields). Raises HTTP 413 beyond the size limit."""
    daemon = request.app[_DAEMON]
    limit = daemon.max_upload_bytes
    if request.content_length is not None and request.content_length > limit + 64 * 1024:
        raise web.HTTPRequestEntityTooLarge(
            max_size=limit, actual_size=request.content_length,
            text=json.dumps({"error": f"upload larger than {limit} bytes"}),
            content_type="application/json")
    if not request.content_type.startswith("multipart/"):
        raise CamberError("expected a multipart/form-data upload with a 'file' field")
    try:
        reader = await request.multipart()
    except (ValueError, AssertionError, HttpProcessingError) as err:
        raise CamberError("malformed multipart upload: " + " ".join(str(err).split())) from None
    fields: dict[str, str] = {}
    tmp: Path | None = None
    given = ""
    try:
        while True:
            part = await reader.next()
            if part is None:
                break
            if not isinstance(part, BodyPartReader):
                continue  # a nested multipart: not something slicers send
            name = getattr(part, "name", None)
            if name == "file" and tmp is None:
                given = getattr(part, "filename", None) or ""
                daemon.uploads.mkdir(parents=True, exist_ok=True)
                tmp = daemon.uploads / f".upload-{os.getpid()}-{time.monotonic_ns()}.part"
                size = 0
                with tmp.open("wb") as f:
                    while True:
                        chunk = await part.read_chunk(256 * 1024)
                        if not chunk:
                            break
                        size += len(chunk)
                        if size > limit:
                            raise web.HTTPRequestEntityTooLarge(
                                max_size=limit, actual_size=size,
                                text=json.dumps({"error": f"upload larger than {limit} bytes"}),
                                content_type="application/json")
                        f.write(chunk)
            elif name:
                text = await part.text()
                if len(text) > 64 * 1024:
                    raise CamberError(f"form field {name!r} too long")
                fields[str(name)] = text
    except (ValueError, AssertionError, HttpProcessingError) as err:  # a broken multipart body
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise CamberError("malformed multipart upload: " + " ".join(str(err).split())) from None
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    if tmp is None:
        raise CamberError("no 'file' field in the upload")
    return tmp, given, fields


async def _queue_upload(request: web.Request, origin: str, name_field: str | None = None,
                        allow_cli: bool = False) -> tuple[int, str]:
    daemon = request.app[_DAEMON]
    tmp, given, fields = await _receive_upload(request)
    if allow_cli and fields.get("origin") == "cli":
        origin = "cli"  # `camber jobs --add`
    try:
        name = safe_name(fields.get(name_field or "") or given or "upload")
        settings: Any = None
        if fields.get("settings"):
            try:
                settings = json.loads(fields["settings"])
            except ValueError:
                raise CamberError("settings: not valid JSON") from None
        if not name.lower().endswith(MODEL_SUFFIXES + GCODE_SUFFIXES):
            job = daemon.add_failed_upload(name, origin, "not a model or G-code file "
                                           "(expected .stl, .obj, .3mf or .gcode)")
            raise web.HTTPUnsupportedMediaType(
                text=json.dumps({"error": job.reason, "id": job.id}),
                content_type="application/json")
        settings = daemon.check_settings(settings)
        dest = unique_path(daemon.uploads, name)
        if dest.resolve().parent != daemon.uploads.resolve():
            raise CamberError(f"unusable file name {given!r}")
        os.replace(tmp, dest)
        job = daemon.add_job(dest, dest.name, origin, settings=settings)
        return job.id, dest.name
    finally:
        tmp.unlink(missing_ok=True)


# --- handlers ------------------------------------------------------------------------------
async def get_status(request: web.Request) -> web.Response:
    return web.json_response(request.app[_DAEMON].status())


async def get_jobs(request: web.Request) -> web.Response:
    return web.json_response({"jobs": [j.to_dict() for j in request.app[_DAEMON].store.all_jobs()]})


async def post_job(request: web.Request) -> web.Response:
    job_id, _ = await _queue_upload(request, "api", allow_cli=True)
    return web.json_response({"id": job_id}, status=201)


def _job_id(request: web.Request) -> int:
    try:
        return int(request.match_info["id"])
    except ValueError:
        raise web.HTTPNotFound(text=json.dumps({"error": "no such job"}),
                               content_type="application/json") from None


async def get_job(request: web.Request) -> web.Response:
    daemon = request.app[_DAEMON]
    try:
        job = daemon.store.get(_job_id(request))
    except JobStoreError as err:
        return _error(404, str(err))
    return web.json_response({**job.to_dict(), "history": daemon.store.history(job.id)})


async def cancel_job(request: web.Request) -> web.Response:
    await request.app[_DAEMON].cancel_job(_job_id(request))
    return web.json_response({"ok": True})


async def move_job(request: web.Request) -> web.Response:
    try:
        body = await request.json()
        position = int(body["position"])
    except (ValueError, KeyError, TypeError):
        return _error(400, 'expected JSON {"position": <int>}')
    queue = request.app[_DAEMON].move_job(_job_id(request), position)
    return web.json_response({"ok": True, "queue": [j.id for j in queue]})


async def job_preview(request: web.Request) -> web.Response:
    daemon = request.app[_DAEMON]
    try:
        layer = int(request.query.get("layer", "0"))
    except ValueError:
        return _error(400, "layer must be an integer")
    try:
        data = await daemon.preview(_job_id(request), layer)
    except JobStoreError as err:
        return _error(404, str(err))
    except (IndexError, FileNotFoundError) as err:
        return _error(404, str(err))
    return web.json_response(data)


async def printer_action(request: web.Request) -> web.Response:
    action = request.match_info["action"]
    if action not in ("connect", "pause", "resume", "cancel", "emergency_stop", "start_next"):
        return _error(404, f"unknown printer action {action!r}")
    try:
        await request.app[_DAEMON].printer_action(action)
    except (RuntimeError, ValueError) as err:
        return _error(409, str(err))
    return web.json_response({"ok": True})


async def printer_command(request: web.Request) -> web.Response:
    try:
        body = await request.json()
        line = str(body["command"]).strip()
    except (ValueError, KeyError, TypeError):
        return _error(400, 'expected JSON {"command": "M105"}')
    if not line or "\n" in line or "\r" in line or len(line) > 80:
        return _error(400, "one G-code line of at most 80 characters")
    try:
        await request.app[_DAEMON].console(line)
    except (RuntimeError, ValueError) as err:
        return _error(409, str(err))
    return web.json_response({"ok": True})


async def websocket(request: web.Request) -> web.WebSocketResponse:
    daemon = request.app[_DAEMON]
    ws = web.WebSocketResponse(heartbeat=20)
    await ws.prepare(request)
    queue = daemon.events.subscribe()
    try:
        for event in daemon.snapshot_events():
            await ws.send_json(event)

        async def reader() -> None:
            async for msg in ws:  # the client sends nothing we need; notice it closing
                if msg.type in (WSMsgType.CLOSE, WSMsgType.ERROR):
                    break

        read_task = asyncio.create_task(reader())
        try:
            while not ws.closed and not read_task.done():
                get = asyncio.create_task(queue.get())
                done, _ = await asyncio.wait({get, read_task},
                                             return_when=asyncio.FIRST_COMPLETED)
                if get not in done:
                    get.cancel()
                    break
                item = get.result()
                if item is None:  # the hub dropped us (too slow) or the daemon stops
                    break
                await ws.send_json(item)
        finally:
            read_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await read_task
    except (ConnectionResetError, RuntimeError):
        pass
    finally:
        daemon.events.unsubscribe(queue)
        await ws.close()
    return ws


# --- the OctoPrint calls slicers use ---------------------------------------------------------
async def octo_version(request: web.Request) -> web.Response:
    daemon = request.app[_DAEMON]
    return web.json_response({"api": "0.1", "server": OCTOPRINT_VERSION,
                              "text": f"OctoPrint {OCTOPRINT_VERSION} (camber {daemon.version})"})


async def octo_upload(request: web.Request) -> web.Response:
    job_id, name = await _queue_upload(request, "octoprint")
    base = f"{request.scheme}://{request.host}"
    return web.json_response({
        "files": {"local": {"name": name, "path": name, "origin": "local",
                            "refs": {"resource": f"{base}/api/files/local/{name}",
                                     "download": f"{base}/api/jobs/{job_id}"}}},
        "done": True, "effectiveSelect": True, "effectivePrint": True, "camber_job": job_id,
    }, status=201)


async def octo_files(request: web.Request) -> web.Response:
    daemon = request.app[_DAEMON]
    files = [{"name": j.name, "path": j.name, "type": "machinecode", "origin": "local",
              "date": int(j.created)} for j in daemon.store.all_jobs()]
    return web.json_response({"files": files, "free": 0, "total": 0})


def make_app(daemon: Daemon) -> web.Application:
    """The aiohttp application of the daemon's API."""
    app = web.Application(middlewares=[_auth], client_max_size=daemon.max_upload_bytes + 2**20)
    app[_DAEMON] = daemon
    app.add_routes([
        web.get("/api/status", get_status),
        web.get("/api/jobs", get_jobs),
        web.post("/api/jobs", post_job),
        web.get("/api/jobs/{id}", get_job),
        web.post("/api/jobs/{id}/cancel", cancel_job),
        web.post("/api/jobs/{id}/move", move_job),
        web.get("/api/jobs/{id}/preview", job_preview),
        web.post("/api/printer/command", printer_command),
        web.post("/api/printer/{action}", printer_action),
        web.get("/api/ws", websocket),
        web.get("/api/version", octo_version),
        web.post("/api/files/local", octo_upload),
        web.get("/api/files", octo_files),
    ])
    return app
