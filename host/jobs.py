"""The job store: every job and its history in one SQLite file (`<data>/jobs.sqlite3`).

States: queued (waiting to be sliced, or G-code waiting to be checked), slicing, ready (G-code
at hand, waiting for the printer), printing, paused, done, failed, cancelled, interrupted (the
daemon stopped or crashed while it printed). The pending queue is the queued, slicing and ready
jobs, ordered by `position`. Each change of state is a row in `history`, so the database tells
what happened to every job. Times are UNIX seconds.

Writes are committed at once (WAL journal), so a kill -9 loses nothing that was reported.
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

STATES = ("queued", "slicing", "ready", "printing", "paused", "done", "failed", "cancelled",
          "interrupted")
PENDING = ("queued", "slicing", "ready")
ACTIVE = ("printing", "paused")
FINAL = ("done", "failed", "cancelled", "interrupted")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    file TEXT NOT NULL,
    origin TEXT NOT NULL,
    source TEXT,
    sidecar TEXT,
    gcode TEXT,
    state TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT '',
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    settings TEXT NOT NULL DEFAULT '{}',
    stats TEXT NOT NULL DEFAULT '{}',
    progress REAL NOT NULL DEFAULT 0,
    layer INTEGER,
    layer_count INTEGER,
    position REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS history (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id INTEGER NOT NULL REFERENCES jobs(id),
    time REAL NOT NULL,
    state TEXT NOT NULL,
    message TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS history_job ON history(job_id);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
"""


@dataclass
class Job:
    """One job as stored. `file` is where its input is now; `source` where it came from (the
    inbox path it was dropped as, or the uploaded name); `gcode` the file to stream."""

    id: int
    name: str
    file: str
    origin: str  # "inbox", "api", "octoprint", "cli"
    state: str
    created: float
    position: float
    source: str | None = None
    sidecar: str | None = None
    gcode: str | None = None
    reason: str = ""
    started: float | None = None
    finished: float | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)
    progress: float = 0.0
    layer: int | None = None
    layer_count: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """The job as the API shows it (the daemon API contract's fields, plus origin)."""
        return {
            "id": self.id, "name": self.name, "file": self.file, "state": self.state,
            "reason": self.reason, "created": self.created, "started": self.started,
            "finished": self.finished, "settings": self.settings, "stats": self.stats,
            "progress": self.progress, "layer": self.layer, "layer_count": self.layer_count,
            "origin": self.origin,
        }


class JobStoreError(Exception):
    """A request the store refuses (unknown job, cancel of a finished job, ...)."""


class NoSuchJob(JobStoreError):
    """No job has that id (the API answers 404, not 409)."""


def _row_to_job(row: sqlite3.Row) -> Job:
    d = dict(row)
    d["settings"] = json.loads(d["settings"] or "{}")
    d["stats"] = json.loads(d["stats"] or "{}")
    return Job(**d)


class JobStore:
    """The SQLite job store. Not thread-safe: use it from the daemon's event loop only."""

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        if readonly:
            self._db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(self.path), isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
        self._db.row_factory = sqlite3.Row

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    # --- reading -----------------------------------------------------------------------------
    def get(self, job_id: int) -> Job:
        """One job; JobStoreError when there is none with that id."""
        row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None:
            raise NoSuchJob(f"no job {job_id}")
        return _row_to_job(row)

    def all_jobs(self, states: tuple[str, ...] | None = None) -> list[Job]:
        """Jobs (all, or those in `states`): the printing one, the queue in order, then the
        finished ones, newest first."""
        if states is None:
            rows = self._db.execute("SELECT * FROM jobs ORDER BY id").fetchall()
        else:
            marks = ", ".join("?" for _ in states)
            rows = self._db.execute(f"SELECT * FROM jobs WHERE state IN ({marks}) ORDER BY id",
                                    tuple(states)).fetchall()
        jobs = [_row_to_job(r) for r in rows]

        def order(j: Job) -> tuple[int, float]:
            if j.state in ACTIVE:
                return (0, j.id)
            if j.state in PENDING:
                return (1, j.position)
            return (2, -j.id)  # history: newest first

        return sorted(jobs, key=order)

    def queue(self) -> list[Job]:
        """The pending jobs (queued, slicing, ready) in queue order."""
        return self.all_jobs(PENDING)

    def active(self) -> Job | None:
        """The job that is printing or paused, if any."""
        jobs = self.all_jobs(ACTIVE)
        return jobs[0] if jobs else None

    def history(self, job_id: int) -> list[dict[str, Any]]:
        """The job's history rows: time, state, message, oldest first."""
        rows = self._db.execute(
            "SELECT time, state, message FROM history WHERE job_id = ? ORDER BY id", (job_id,)
        ).fetchall()
        return [dict(r) for r in rows]

    def known_files(self) -> set[str]:
        """Every input and sidecar path any job refers to (to find files not yet taken)."""
        out: set[str] = set()
        for row in self._db.execute("SELECT file, sidecar FROM jobs"):
            out.add(row["file"])
            if row["sidecar"]:
                out.add(row["sidecar"])
        return out

    # --- writing -----------------------------------------------------------------------------
    def add(self, name: str, file: str, origin: str, *, source: str | None = None,
            sidecar: str | None = None, settings: dict[str, Any] | None = None,
            state: str = "queued", reason: str = "") -> Job:
        """Add a job at the end of the queue (or already failed, with its reason)."""
        now = time.time()
        row = self._db.execute("SELECT COALESCE(MAX(position), 0) + 1 FROM jobs").fetchone()
        cur = self._db.execute(
            "INSERT INTO jobs (name, file, origin, source, sidecar, state, reason, created, "
            "settings, position, finished) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (name, file, origin, source, sidecar, state, reason, now,
             json.dumps(settings or {}), float(row[0]), now if state in FINAL else None),
        )
        job_id = int(cur.lastrowid or 0)
        self._log(job_id, state, reason or f"added from {origin}")
        return self.get(job_id)

    def _log(self, job_id: int, state: str, message: str) -> None:
        self._db.execute("INSERT INTO history (job_id, time, state, message) VALUES (?, ?, ?, ?)",
                         (job_id, time.time(), state, message))

    def set_state(self, job_id: int, state: str, reason: str = "", **fields: Any) -> Job:
        """Move a job to `state` (with a reason or message) and update other fields."""
        if state not in STATES:
            raise JobStoreError(f"unknown state {state!r}")
        job = self.get(job_id)
        now = time.time()
        values: dict[str, Any] = {"state": state, "reason": reason}
        if state == "printing" and job.started is None:
            values["started"] = now
        if state in FINAL:
            values["finished"] = now
        values.update(fields)
        self._update(job_id, values)
        self._log(job_id, state, reason)
        return self.get(job_id)

    def update(self, job_id: int, **fields: Any) -> None:
        """Update fields that are not the state (progress, layer, stats, gcode, file ...)."""
        self._update(job_id, fields)

    def _update(self, job_id: int, fields: dict[str, Any]) -> None:
        allowed = {"state", "reason", "started", "finished", "settings", "stats", "progress",
                   "layer", "layer_count", "gcode", "file", "sidecar", "name"}
        bad = set(fields) - allowed
        if bad:
            raise JobStoreError(f"cannot set {sorted(bad)}")
        if not fields:
            return
        vals = [json.dumps(v) if k in ("settings", "stats") else v for k, v in fields.items()]
        cols = ", ".join(f"{k} = ?" for k in fields)
        self._db.execute(f"UPDATE jobs SET {cols} WHERE id = ?", (*vals, job_id))

    def cancel(self, job_id: int) -> Job:
        """Cancel a pending job. (A printing job is cancelled through the printer.)"""
        job = self.get(job_id)
        if job.state not in PENDING:
            raise JobStoreError(f"job {job_id} is {job.state}, not waiting in the queue")
        return self.set_state(job_id, "cancelled", "cancelled by the user")

    def move(self, job_id: int, position: int) -> list[Job]:
        """Put a pending job at `position` (0 = first) of the pending queue; returns the queue."""
        job = self.get(job_id)
        if job.state not in PENDING:
            raise JobStoreError(f"job {job_id} is {job.state}, not waiting in the queue")
        others = [j for j in self.queue() if j.id != job_id]
        position = max(0, min(int(position), len(others)))
        order = [*others[:position], job, *others[position:]]
        self._db.execute("BEGIN")
        try:
            for i, j in enumerate(order, start=1):
                self._db.execute("UPDATE jobs SET position = ? WHERE id = ?", (float(i), j.id))
            self._db.execute("COMMIT")
        except Exception:
            self._db.execute("ROLLBACK")
            raise
        return self.queue()

    def recover(self) -> list[Job]:
        """After a restart: a job that was printing or paused is `interrupted`; one that was
        being sliced goes back to `queued` (slicing again is harmless). Returns the changed."""
        changed = []
        for job in self.all_jobs(ACTIVE):
            changed.append(self.set_state(
                job.id, "interrupted",
                f"the daemon stopped while this job was {job.state} "
                f"(at {job.progress * 100:.0f}%, layer {job.layer})"))
        for job in self.all_jobs(("slicing",)):
            changed.append(self.set_state(job.id, "queued", "slicing restarted after a restart"))
        return changed
