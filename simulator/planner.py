"""Marlin's motion planner as a queue of timed blocks (accelerations ignored).

Times are real seconds (monotonic); block durations are simulated seconds times the time scale.
"""

from __future__ import annotations

from collections import deque


class Planner:
    """A ring of `size` blocks of which `size - 1` are usable, as in Marlin's planner."""

    def __init__(self, size: int = 16, time_scale: float = 1.0) -> None:
        self.size = size
        self.time_scale = time_scale
        self._ends: deque[float] = deque()
        self.blocks_total = 0
        self.busy_until = 0.0

    def _retire(self, now: float) -> None:
        ends = self._ends
        while ends and ends[0] <= now:
            ends.popleft()

    def planned(self, now: float) -> int:
        """Blocks queued or running at `now`."""
        self._retire(now)
        return len(self._ends)

    def moves_free(self, now: float) -> int:
        """Free blocks (Marlin's `planner.moves_free()`: size - 1 - planned)."""
        return self.size - 1 - self.planned(now)

    def add(self, now: float, duration_s: float) -> float:
        """Queue a move of `duration_s` simulated seconds; returns when it ends (real s)."""
        start = max(now, self.busy_until)
        end = start + duration_s * self.time_scale
        self._ends.append(end)
        self.busy_until = end
        self.blocks_total += 1
        return end

    def next_end(self, now: float) -> float | None:
        """When the oldest planned block ends, or None when the planner is empty."""
        self._retire(now)
        return self._ends[0] if self._ends else None

    def idle_at(self, now: float) -> float:
        """When every planned move has finished (now if nothing is planned)."""
        return max(now, self.busy_until)

    def clear(self, now: float) -> None:
        """Drop every block (quick stop, kill or reset)."""
        self._ends.clear()
        self.busy_until = now
