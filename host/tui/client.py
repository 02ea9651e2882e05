"""The dashboard's client of the daemon's local API (HTTP + WebSocket, see DEVELOPING.md).

Everything the dashboard knows comes through here. The client holds no printer state: it turns
calls into requests and answers into plain dicts, and reads defensively, because the daemon may be
a newer or older version than the dashboard.
"""

from __future__ import annotations

import json
import re
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import aiohttp

PRINTER_ACTIONS = ("connect", "pause", "resume", "cancel", "emergency_stop", "start_next")

_STARTUP = re.compile(r"camber serve:.*?\bapi=(?P<api>\S+)")


class DaemonError(Exception):
    """The daemon answered, but refused or failed the request (HTTP 4xx/5xx)."""

    def __init__(self, status: int, message: str) -> None:
        self.status = status
        self.message = message
        super().__init__(f"{status}: {message}")


class DaemonUnreachable(Exception):
    """No daemon answers at the URL (refused, reset, timed out)."""


@dataclass(frozen=True)
class StartupLine:
    """What `camber serve` prints on start-up: `camber serve: api=URL key=KEY inbox=DIR ...`."""

    api: str
    key: str | None
    inbox: str | None
    fields: dict[str, str]


def parse_startup_line(line: str) -> StartupLine | None:
    """Parse the daemon's start-up line (None when `line` is not it)."""
    m = _STARTUP.search(line)
    if not m:
        return None
    fields = dict(re.findall(r"\b(\w+)=(\S+)", line[m.start():]))
    return StartupLine(api=fields["api"].rstrip("/"), key=fields.get("key"),
                       inbox=fields.get("inbox"), fields=fields)


def _error_text(body: str) -> str:
    """The readable part of an error body (JSON `error`/`reason`/`message`, or the text)."""
    try:
        data = json.loads(body)
    except ValueError:
        return body.strip()[:200] or "no detail"
    if isinstance(data, dict):
        for k in ("error", "reason", "message", "detail"):
            if data.get(k):
                return str(data[k])
    return str(data)[:200]


class DaemonClient:
    """An aiohttp client of one daemon (`url` like http://127.0.0.1:8765, `key` its API key).

    Create it inside a running event loop (the session binds to it); `close()` when done.
    """

    def __init__(self, url: str, key: str | None, timeout: float = 5.0) -> None:
        self.url = url.rstrip("/")
        self.key = key
        self._timeout = aiohttp.ClientTimeout(total=timeout)
        self._session: aiohttp.ClientSession | None = None

    def _headers(self) -> dict[str, str]:
        return {"X-Api-Key": self.key} if self.key else {}

    def _sess(self) -> aiohttp.ClientSession:
        if self._session is None or self._session.closed:
            self._session = aiohttp.ClientSession(headers=self._headers(), timeout=self._timeout)
        return self._session

    async def close(self) -> None:
        """Close the HTTP session (open WebSockets end with it)."""
        if self._session is not None and not self._session.closed:
            await self._session.close()
        self._session = None

    async def _request(self, method: str, path: str, body: Any = None) -> Any:
        try:
            async with self._sess().request(method, self.url + path, json=body) as resp:
                text = await resp.text()
                if resp.status >= 400:
                    raise DaemonError(resp.status, _error_text(text))
                if not text:
                    return {}
                try:
                    return json.loads(text)
                except ValueError as err:
                    raise DaemonError(resp.status, f"not JSON: {text[:80]!r}") from err
        except (aiohttp.ClientConnectionError, TimeoutError, OSError) as err:
            raise DaemonUnreachable(f"{self.url}: {err.__class__.__name__}: {err}") from err

    async def status(self) -> dict[str, Any]:
        """`GET /api/status`: printer, current job, queue and daemon info."""
        data = await self._request("GET", "/api/status")
        return data if isinstance(data, dict) else {}

    async def jobs(self) -> list[dict[str, Any]]:
        """`GET /api/jobs`: every job the daemon knows (queue and history)."""
        data = await self._request("GET", "/api/jobs")
        jobs = data.get("jobs") if isinstance(data, dict) else data
        return [j for j in jobs or [] if isinstance(j, dict)]

    async def preview(self, job_id: Any, layer: int) -> dict[str, Any]:
        """`GET /api/jobs/{id}/preview?layer=K`: the layer's extrusion polylines."""
        data = await self._request("GET", f"/api/jobs/{job_id}/preview?layer={int(layer)}")
        return data if isinstance(data, dict) else {}

    async def printer(self, action: str) -> dict[str, Any]:
        """`POST /api/printer/{action}` (connect, pause, resume, cancel, emergency_stop, ...)."""
        if action not in PRINTER_ACTIONS:
            raise ValueError(f"unknown printer action {action!r}")
        data = await self._request("POST", f"/api/printer/{action}")
        return data if isinstance(data, dict) else {}

    async def command(self, line: str) -> dict[str, Any]:
        """`POST /api/printer/command`: send one G-code line; replies arrive as console events."""
        data = await self._request("POST", "/api/printer/command", {"command": line})
        return data if isinstance(data, dict) else {}

    async def cancel_job(self, job_id: Any) -> dict[str, Any]:
        """`POST /api/jobs/{id}/cancel`."""
        data = await self._request("POST", f"/api/jobs/{job_id}/cancel")
        return data if isinstance(data, dict) else {}

    async def move_job(self, job_id: Any, position: int) -> dict[str, Any]:
        """`POST /api/jobs/{id}/move` to `position` in the queue (0 = next)."""
        data = await self._request("POST", f"/api/jobs/{job_id}/move", {"position": position})
        return data if isinstance(data, dict) else {}

    async def events(self) -> AsyncIterator[dict[str, Any]]:
        """The event WebSocket (`GET /api/ws?key=KEY`): yields each event as a dict.

        Ends when the daemon closes the socket; raises DaemonUnreachable when it cannot connect.
        """
        params = {"key": self.key} if self.key else None
        try:
            ws = await self._sess().ws_connect(self.url + "/api/ws", params=params,
                                               heartbeat=10.0, timeout=aiohttp.ClientWSTimeout(
                                                   ws_close=2.0))
        except aiohttp.WSServerHandshakeError as err:
            raise DaemonError(err.status, err.message) from err
        except (aiohttp.ClientConnectionError, TimeoutError, OSError) as err:
            raise DaemonUnreachable(f"{self.url}: {err.__class__.__name__}: {err}") from err
        try:
            async for msg in ws:
                if msg.type == aiohttp.WSMsgType.TEXT:
                    try:
                        event = json.loads(msg.data)
                    except ValueError:
                        continue
                    if isinstance(event, dict):
                        yield event
                elif msg.type in (aiohttp.WSMsgType.ERROR, aiohttp.WSMsgType.CLOSED):
                    break
        finally:
            await ws.close()
