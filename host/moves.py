"""What the job's G-code has done to the machine, as far as the host needs it (sans-I/O):
absolute or relative positioning, the last position and feed rate, filament fed, and a rough
duration per move; and the moves that lift the head on pause and cancel and lower it back.

Units: mm, mm/min for F (as in G-code), s for durations.
"""

from __future__ import annotations

import math
import re
from collections import deque

_WORD_RE = re.compile(r"([A-Z])\s*(-?\d*\.?\d+)")


class Tracker:
    """Follows G0/G1/G92/G90/G91/M82/M83/G28 in the job as it is sent."""

    def __init__(self) -> None:
        self.absolute = True
        self.absolute_e = True
        self.pos = {"X": 0.0, "Y": 0.0, "Z": 0.0, "E": 0.0}
        self.z_known = False
        self.feed = 1500.0           # mm/min
        self.filament_mm = 0.0
        self.lifted = 0.0            # mm the head is lifted by the host (pause)
        self.recent: deque[float] = deque(maxlen=24)   # durations of the last moves (s)

    def feed_line(self, command: str) -> float:
        """Take one job command into account; return its estimated duration in seconds."""
        head = command.split(None, 1)[0].upper() if command else ""
        if head in ("G0", "G1", "G00", "G01"):
            return self._move(command)
        if head == "G90":
            self.absolute = True
            self.absolute_e = True
        elif head == "G91":
            self.absolute = False
            self.absolute_e = False
        elif head == "M82":
            self.absolute_e = True
        elif head == "M83":
            self.absolute_e = False
        elif head == "G92":
            for k, v in self._words(command).items():
                if k in self.pos:
                    self.pos[k] = v
        elif head == "G28":
            self.z_known = False
        return 0.0

    @staticmethod
    def _words(command: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for letter, value in _WORD_RE.findall(command.upper()[2:]):
            try:
                out[letter] = float(value)
            except ValueError:
                continue
        return out

    def _move(self, command: str) -> float:
        w = self._words(command)
        if "F" in w and w["F"] > 0:
            self.feed = w["F"]
        dist2 = 0.0
        for axis in "XYZ":
            if axis in w:
                target = w[axis] if self.absolute else self.pos[axis] + w[axis]
                dist2 += (target - self.pos[axis]) ** 2
                self.pos[axis] = target
                if axis == "Z" and self.absolute:
                    self.z_known = True
        if "E" in w:
            de = w["E"] - self.pos["E"] if self.absolute_e else w["E"]
            self.pos["E"] = w["E"] if self.absolute_e else self.pos["E"] + w["E"]
            if de > 0:
                self.filament_mm += de
            if dist2 == 0.0:
                dist2 = de * de
        duration = math.sqrt(dist2) / (self.feed / 60.0) if self.feed > 0 else 0.0
        self.recent.append(duration)
        return duration

    def longest_recent(self) -> float:
        """The longest estimated duration among the last moves (s)."""
        return max(self.recent, default=0.0)

    def lift(self, mm: float, z_max: float, feed: float) -> list[str]:
        """Commands that lift the head by up to `mm` (less near z_max); [] if already lifted."""
        if self.lifted > 0:
            return []
        room = z_max - self.pos["Z"] if self.z_known else mm
        amount = round(max(0.0, min(mm, room)), 3)
        if amount <= 0:
            return []
        self.lifted = amount
        return self._relative_z(amount, feed)

    def lower(self, feed: float) -> list[str]:
        """Commands that undo :meth:`lift` and restore the job's feed rate."""
        if self.lifted <= 0:
            return []
        amount, self.lifted = self.lifted, 0.0
        return [*self._relative_z(-amount, feed), f"G1 F{self.feed:g}"]

    def _relative_z(self, dz: float, feed: float) -> list[str]:
        move = f"G1 Z{dz:g} F{feed:g}"
        if not self.absolute:
            return [move]
        # Marlin's G90 sets E absolute too: put back a relative E mode (M83) the job had.
        restore = ["G90"] if self.absolute_e else ["G90", "M83"]
        return ["G91", move, *restore]
