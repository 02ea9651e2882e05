"""Clearance and reach: refuse a toolpath the head would hit or the machine cannot reach.

Public API (the contract in DEVELOPING.md):

- :class:`Violation` — one record (or a merged run of adjacent violating moves).
- :class:`CheckReport` — the violations plus a summary; ``.ok`` and ``.to_json()``.
- :func:`check_toolpath` — the whole check of a job.

Units: mm and degrees throughout.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .profile import Profile
from .surfaces import Surface
from .toolpath import Toolpath

#: Default collision tolerance: material may stand this far (mm) above the head's underside.
DEFAULT_TOLERANCE = 0.05


@dataclass(frozen=True)
class Violation:
    """Where the head collides with printed material or the machine cannot reach.

    Attributes:
        layer: layer index k of the (first) offending move (-1 before the first layer).
        x, y, z: machine coordinates (mm) of the worst point of the run.
        what: the part that collides or the limit ("nozzle cone", "nozzle hex", "heater block",
            "gantry", "build volume x", "joint J2", ...).
        amount: how far, in `unit` (mm of interference or outside a range, degrees past a
            joint limit); the worst over the run.
        unit: "mm" or "deg".
        move: index of the first offending move in the toolpath.
        count: number of adjacent offending moves merged into this record.
    """

    layer: int
    x: float
    y: float
    z: float
    what: str
    amount: float
    unit: str
    move: int
    count: int = 1

    def to_json(self) -> dict[str, Any]:
        """The record as plain JSON types (coordinates rounded to microns)."""
        d = asdict(self)
        for k in ("x", "y", "z"):
            d[k] = round(float(d[k]), 3)
        d["amount"] = round(float(d["amount"]), 4)
        return d

    def line(self) -> str:
        """One human-readable line, e.g. `layer 12 at x=101.20 y=95.00 z=3.40: heater block ...`."""
        runs = f" ({self.count} moves from move {self.move})" if self.count > 1 else (
            f" (move {self.move})")
        verb = "out of range by" if self.what.startswith(("build volume", "joint", "arm")) else (
            "collides by")
        return (f"layer {self.layer} at x={self.x:.2f} y={self.y:.2f} z={self.z:.2f}: "
                f"{self.what} {verb} {self.amount:.3f} {self.unit}{runs}")


@dataclass
class CheckReport:
    """The result of a clearance and reach check.

    Attributes:
        violations: merged violation records in toolpath order.
        summary: counts and figures (moves checked, layers, time, worst amount per kind...).
    """

    violations: list[Violation] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when nothing collides and everything is in reach."""
        return not self.violations

    def to_json(self) -> dict[str, Any]:
        """`{"ok": bool, "violations": [records], "summary": {...}}`."""
        return {
            "ok": self.ok,
            "violations": [v.to_json() for v in self.violations],
            "summary": dict(self.summary),
        }

    def lines(self, limit: int = 20) -> list[str]:
        """Human-readable report lines (at most `limit` records, then a count of the rest)."""
        out = [v.line() for v in self.violations[:limit]]
        if len(self.violations) > limit:
            out.append(f"... and {len(self.violations) - limit} more")
        return out


def check_toolpath(toolpath: Toolpath, profile: Profile, surface: Surface,
                   tolerance: float = DEFAULT_TOLERANCE) -> CheckReport:
    """Check every move of `toolpath` for head clearance and reach on `profile`.

    Args:
        toolpath: the job (points (N, 3) mm).
        profile: machine profile (head geometry, build volume, arm).
        surface: the slicing surface the layers lie on (for the closed-form filters).
        tolerance: allowed interference in mm.
    """
    from .reach import check_reach

    violations = check_reach(toolpath, profile)
    summary: dict[str, Any] = {
        "moves": int(toolpath.n_moves),
        "layers": int(np.unique(toolpath.layer[toolpath.layer >= 0]).size)
        if toolpath.n_moves else 0,
        "violations": len(violations),
        "tolerance_mm": tolerance,
        "surface": surface.spec(),
    }
    return CheckReport(violations, summary)


def merge_runs(moves: np.ndarray, amounts: np.ndarray, where: np.ndarray, toolpath: Toolpath,
               what: str, unit: str, gap: int = 1) -> list[Violation]:
    """Merge violating moves into one record per run of adjacent moves in one layer.

    Args:
        moves: (M,) int indices of violating moves (any order, may repeat).
        amounts: (M,) float how far each violates (mm or deg).
        where: (M, 3) float the worst point (mm) of each move.
        toolpath: the job (for layer numbers).
        what: the name of the colliding part or limit.
        unit: "mm" or "deg".
        gap: moves whose indices differ by at most this belong to one run.

    Returns:
        One :class:`Violation` per run, worst point and amount of the run, in toolpath order.
    """
    moves = np.asarray(moves, dtype=np.int64)
    if moves.size == 0:
        return []
    amounts = np.asarray(amounts, dtype=float)
    where = np.asarray(where, dtype=float).reshape(-1, 3)
    order = np.lexsort((-amounts, moves))
    moves, amounts, where = moves[order], amounts[order], where[order]
    if toolpath.n_moves:
        layers = toolpath.layer[np.clip(moves, 0, toolpath.n_moves - 1)].astype(np.int64)
    else:
        layers = np.full(moves.shape, -1, dtype=np.int64)
    new_run = np.ones(moves.shape, dtype=bool)
    new_run[1:] = (np.diff(moves) > gap) | (np.diff(layers) != 0)
    run_id = np.cumsum(new_run) - 1
    starts = np.flatnonzero(new_run)
    n_runs = starts.size
    # worst entry of each run: sort by (run, -amount) and take the first of each run
    worst_order = np.lexsort((-amounts, run_id))
    first_of_run = np.flatnonzero(np.r_[True, np.diff(run_id[worst_order]) != 0])
    worst = worst_order[first_of_run]
    # count distinct moves per run
    distinct = np.r_[True, np.diff(moves) != 0]
    counts = np.bincount(run_id, weights=distinct.astype(float), minlength=n_runs).astype(int)
    return [
        Violation(int(layers[s]), float(where[w, 0]), float(where[w, 1]), float(where[w, 2]),
                  what, float(amounts[w]), unit, int(moves[s]), int(c))
        for s, w, c in zip(starts, worst, counts, strict=True)
    ]
