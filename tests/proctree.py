"""Process trees from /proc, for tests that prove a program's children end with it."""

from __future__ import annotations

from pathlib import Path


def _procs() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, state) of every process (from /proc)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        found[int(entry.name)] = (int(fields[1]), fields[0])
    return found


def tree(root: int) -> set[int]:
    """`root` and its live descendants (the daemon, its simulator, its slicing worker)."""
    procs = _procs()
    found = {root} if root in procs and procs[root][1] != "Z" else set()
    grew = True
    while grew:
        grew = False
        for pid, (ppid, state) in procs.items():
            if ppid in found and pid not in found and state != "Z":
                found.add(pid)
                grew = True
    return found


def alive(pids: set[int]) -> set[int]:
    """Those of `pids` that are still running (not gone, not zombies)."""
    procs = _procs()
    return {p for p in pids if p in procs and procs[p][1] != "Z"}
