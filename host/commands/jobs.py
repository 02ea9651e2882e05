"""`camber jobs`: the queue and history, from the running daemon or from its database."""

from __future__ import annotations

import argparse
import json
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from ..errors import CamberError


def register(sub: Any, common: argparse.ArgumentParser) -> None:
    """Add `jobs` to the CLI."""
    p = sub.add_parser(
        "jobs", parents=[common], help="list the job queue and history",
        description="List jobs (id, file, state, reason, times) from the running daemon, or "
                    "from the data folder's database when the daemon is down.",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--data", metavar="DIR", default="camber-data",
                   help="the daemon's data folder (default ./camber-data)")
    p.add_argument("--api", metavar="HOST:PORT",
                   help="the daemon's API (default: the address in DATA/daemon.json)")
    p.add_argument("--key", metavar="KEY", help="API key (default: DATA/api-key)")
    p.add_argument("--add", metavar="FILE", action="append", default=[],
                   help="queue a model or G-code file on the running daemon (repeatable)")
    p.add_argument("--settings", metavar="JSON",
                   help='settings for --add, e.g. \'{"surface": "auto", "infill": 0.2}\'')
    p.add_argument("--cancel", metavar="ID", type=int, action="append", default=[],
                   help="cancel a job on the running daemon (repeatable)")
    p.set_defaults(func=_jobs)


def _from_api(url: str, key: str | None) -> list[dict[str, Any]] | None:
    req = urllib.request.Request(url.rstrip("/") + "/api/jobs",
                                 headers={"X-Api-Key": key or ""})
    try:
        with urllib.request.urlopen(req, timeout=3) as resp:
            data = json.loads(resp.read().decode("utf-8"))
    except urllib.error.HTTPError as err:
        if err.code == 401:
            raise CamberError("the daemon refused the API key (give --key)", url) from None
        return None
    except (urllib.error.URLError, OSError, ValueError):
        return None
    jobs = data.get("jobs") if isinstance(data, dict) else None
    return jobs if isinstance(jobs, list) else None


def _call(url: str, key: str | None, path: str, body: bytes, ctype: str) -> dict[str, Any]:
    """POST to the running daemon; CamberError with the daemon's reason on refusal."""
    req = urllib.request.Request(url.rstrip("/") + path, data=body, method="POST",
                                 headers={"X-Api-Key": key or "", "Content-Type": ctype})
    try:
        with urllib.request.urlopen(req, timeout=60) as resp:
            data = json.loads(resp.read().decode("utf-8") or "{}")
    except urllib.error.HTTPError as err:
        try:
            why = json.loads(err.read().decode("utf-8")).get("error", "")
        except ValueError:
            why = ""
        raise CamberError(f"refused ({err.code}): {why or err.reason}", path) from None
    except (urllib.error.URLError, OSError) as err:
        raise CamberError(f"no daemon answers: {err}", url) from None
    return data if isinstance(data, dict) else {}


def _add(url: str, key: str | None, file: Path, settings: str | None) -> int:
    import secrets

    try:
        content = file.read_bytes()
    except OSError as err:
        raise CamberError(f"cannot read: {err.strerror or err}", file) from None
    boundary = secrets.token_hex(16)
    parts = [("origin", "cli")] + ([("settings", settings)] if settings else [])
    body = b"".join(f"--{boundary}\r\nContent-Disposition: form-data; name=\"{k}\"\r\n\r\n"
                    f"{v}\r\n".encode() for k, v in parts)
    body += (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
             f"filename=\"{file.name}\"\r\nContent-Type: application/octet-stream\r\n\r\n"
             ).encode() + content + f"\r\n--{boundary}--\r\n".encode()
    data = _call(url, key, "/api/jobs", body, f"multipart/form-data; boundary={boundary}")
    return int(data.get("id", 0))


def _from_db(data: Path) -> list[dict[str, Any]]:
    from ..daemon import DB_NAME
    from ..jobs import JobStore

    db = data / DB_NAME
    if not db.is_file():
        raise CamberError("no daemon answers and there is no job database here", data)
    store = JobStore(db, readonly=True)
    try:
        return [j.to_dict() for j in store.all_jobs()]
    finally:
        store.close()


def _when(t: Any) -> str:
    return "-" if not isinstance(t, int | float) else time.strftime("%m-%d %H:%M:%S",
                                                                     time.localtime(t))


def _jobs(args: argparse.Namespace) -> int:
    from .dashboard import from_data_folder

    data = Path(args.data).expanduser().resolve()
    url = f"http://{args.api}" if args.api and "://" not in args.api else args.api
    key = args.key
    if url is None or key is None:
        found_url, found_key = from_data_folder(data)
        url = url or found_url
        key = key or found_key
    if args.add or args.cancel:
        if not url:
            raise CamberError("no running daemon found (give --api or --data)", data)
        for f in args.add:
            print(f"queued {f} as job {_add(url, key, Path(f), args.settings)}")
        for job_id in args.cancel:
            _call(url, key, f"/api/jobs/{job_id}/cancel", b"", "application/json")
            print(f"cancelled job {job_id}")
        return 0
    jobs = _from_api(url, key) if url else None
    source = f"daemon at {url}" if jobs is not None else f"database in {data} (daemon down)"
    if jobs is None:
        jobs = _from_db(data)
    if args.json:
        print(json.dumps({"source": source, "jobs": jobs}, indent=1))
        return 0
    print(f"# {len(jobs)} jobs, from the {source}")
    print(f"{'id':>4}  {'state':11s} {'created':14s} {'started':14s} {'finished':14s} "
          f"file / reason")
    for j in jobs:
        reason = f"  ({j.get('reason')})" if j.get("reason") else ""
        print(f"{j.get('id', ''):>4}  {j.get('state', ''):11s} {_when(j.get('created')):14s} "
              f"{_when(j.get('started')):14s} {_when(j.get('finished')):14s} "
              f"{j.get('name', '')}{reason}")
    return 0
