"""Helpers for the streaming tests and the benchmark: G-code jobs to stream and a check of what
a simulator executed against what the job holds."""

from __future__ import annotations

import bisect
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Commands the host itself may add to a job: status queries and messages.
STATUS = {"M105", "M114", "M115", "M110", "M155", "M117", "M73", "M27", "M31"}


def write_job(path: Path, n_moves: int, seed: int = 0, header: bool = True,
              layers_every: int = 500, nonplanar: bool = False) -> list[str]:
    """A job of `n_moves` G1 moves (absolute XYZ, relative E) with `;LAYER:` marks; returns the
    commands as the firmware should run them (comments stripped)."""
    rng = random.Random(seed)
    cmds: list[str] = []
    with path.open("w") as f:
        if header:
            f.write(f";FLAVOR:Marlin\n;TIME:{n_moves // 20}\n")
            f.write(f";LAYER_COUNT:{(n_moves + layers_every - 1) // layers_every}\n")
        for c in ("G90", "M83", "G92 E0"):
            f.write(c + " ; setup\n")
            cmds.append(c)
        z = 0.2
        for i in range(n_moves):
            if i % layers_every == 0:
                f.write(f";LAYER:{i // layers_every}\n")
                z = 0.2 + 0.2 * (i // layers_every)
            x = 60 + rng.random() * 100
            y = 60 + rng.random() * 100
            zz = z + (0.01 * ((x - 110) ** 2 + (y - 110) ** 2) / 100 if nonplanar else 0.0)
            cmd = f"G1 X{x:.3f} Y{y:.3f} Z{zz:.3f} E{rng.random() * 0.05:.5f} F{1800 + i % 7 * 300}"
            f.write(cmd + "\n")
            cmds.append(cmd)
    return cmds


def _status_like(c: str) -> bool:
    head = c.split(" ", 1)[0].upper()
    return head in STATUS or (len(c) <= 6 and sum(x != y for x, y in zip(c, "M105", strict=False))
                              + abs(len(c) - 4) <= 1)


@dataclass
class Delivery:
    """How the executed commands match a job (every job command is unique text).

    `complete`: every job command ran, in order, or a damaged copy of it ran in its place;
    `early`: a job command that ran ahead of its turn and again in its turn (its N was damaged
    in transit, so the firmware ran it unchecked; then it was resent); `reordered`: job
    commands that ran before an earlier one otherwise (must be 0); `doubled`: a job
    command that ran twice (a line whose N was damaged ran unchecked, then was resent);
    `damaged`: job commands that only ran with changed bytes (flips the XOR checksum cannot see,
    or a damaged N run unchecked); `garbage`: other commands the firmware ran unchecked
    (damaged N, tails of lines cut by an RX flush); `host`: status queries the host added;
    `lost`: job commands that never ran in any form (must be empty)."""

    complete: bool = False
    matched: int = 0
    early: int = 0
    reordered: int = 0
    doubled: int = 0
    damaged: int = 0
    garbage: int = 0
    host: int = 0
    lost: list[int] = field(default_factory=list)


def check_delivery(job: list[str], executed: list[str] | list[dict[str, Any]]) -> Delivery:
    """Compare what ran with the job. `executed` is the simulator's commands, or its log records
    (dicts with `cmd` and `n`). A job line that never ran as itself is `damaged` (it ran in a
    form the firmware could not tell from good) when, without records, an unrecognised command
    ran right after its predecessor; with records also when the firmware ran every number
    between its neighbours' numbers (Marlin runs numbers only in sequence) and at least as many
    of those numbered commands were damaged as job lines are missing there (e.g. a line spliced
    by an RX overflow onto a probe's tail, with a bit flip the XOR checksum cannot see). Else it
    is `lost`."""
    index = {c: k for k, c in enumerate(job)}
    d = Delivery()
    seen = [False] * len(job)
    other_after: set[int] = set()  # job index k such that a non-job command ran right after k
    last = -1
    runs: dict[int, int] = {}
    recs = [e if isinstance(e, dict) else {"cmd": e, "n": None} for e in executed]
    ran_numbers: set[int] = set()
    damaged_numbers: list[int] = []
    number_of: dict[int, int] = {}  # job index -> the line number it ran with
    for r in recs:
        k = index.get(r["cmd"])
        if k is not None:
            runs[k] = runs.get(k, 0) + 1
        if r.get("n") is not None:
            ran_numbers.add(int(r["n"]))
    for r in recs:
        c = r["cmd"]
        k = index.get(c)
        n = r.get("n")
        if k is None:
            if n is not None:  # a numbered command: its number tells whose it was
                if c.split(" ", 1)[0].upper() in STATUS:
                    d.host += 1
                else:
                    d.garbage += 1
                    damaged_numbers.append(int(n))
            elif _status_like(c):
                d.host += 1
            else:
                d.garbage += 1
                other_after.add(last)
            continue
        if k > last + 1 and runs[k] >= 2 and not seen[k]:
            d.early += 1   # ran unchecked ahead of its turn; it runs again in its turn
            runs[k] -= 1
            continue
        if seen[k]:
            d.doubled += 1
        elif k < last:
            d.reordered += 1
        else:
            d.matched += 1
        if n is not None:
            number_of[k] = int(n)
        seen[k] = True
        last = max(last, k)
    damaged_numbers.sort()
    for k, ok in enumerate(seen):
        if ok:
            continue
        prev = k - 1
        while prev >= 0 and not seen[prev]:
            prev -= 1
        nxt = k + 1
        while nxt < len(job) and not seen[nxt]:
            nxt += 1
        if prev in other_after:
            d.damaged += 1
            continue
        lo, hi = number_of.get(prev), number_of.get(nxt)
        if lo is not None and hi is not None and lo < hi:
            between = bisect.bisect_left(damaged_numbers, hi) - \
                bisect.bisect_right(damaged_numbers, lo)
            complete = all(x in ran_numbers for x in range(lo + 1, hi))
            if complete and between >= nxt - prev - 1:
                d.damaged += 1
                continue
        d.lost.append(k)
    d.garbage -= d.damaged
    d.complete = not d.lost and d.reordered == 0
    return d
