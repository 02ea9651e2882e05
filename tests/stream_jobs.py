"""Helpers for the streaming tests and the benchmark: G-code jobs to stream and a check of what
a simulator executed against what the job holds."""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from pathlib import Path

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


def _near(a: str, b: str) -> bool:
    return len(a) == len(b) and sum(x != y for x, y in zip(a, b, strict=True)) <= 2


def _status_like(c: str) -> bool:
    head = c.split(" ", 1)[0].upper()
    return head in STATUS or any(_near(c[:4], s) for s in ("M105", "M114"))


@dataclass
class Delivery:
    """How an executed command list matches a job. `complete`: every job command ran in order
    (with the exceptions counted below); `doubled`: a job command ran twice in a row (a line
    whose N was damaged runs unchecked, then is resent); `damaged`: a job command ran with
    changed bytes (two flips that cancel in the XOR checksum, or an unchecked damaged line);
    `host`: status queries and messages the host added (damaged ones included); `unexplained`:
    anything else (must be empty)."""

    complete: bool = False
    matched: int = 0
    doubled: int = 0
    damaged: int = 0
    host: int = 0
    unexplained: list[tuple[int, str]] = field(default_factory=list)
    missing_from: int | None = None


def check_delivery(job: list[str], executed: list[str]) -> Delivery:
    """Walk the executed commands against the job's."""
    d = Delivery()
    j = 0
    for i, c in enumerate(executed):
        if j < len(job) and c == job[j]:
            j += 1
            d.matched += 1
        elif j > 0 and c == job[j - 1]:
            d.doubled += 1
        elif _status_like(c):
            d.host += 1
        elif j < len(job) and _near(c, job[j]):
            d.damaged += 1
            j += 1
        elif j > 0 and _near(c, job[j - 1]):
            d.damaged += 1   # a damaged copy of a line that ran (unchecked), then resent
        else:
            d.unexplained.append((i, c))
    d.complete = j == len(job)
    if not d.complete:
        d.missing_from = j
    return d
