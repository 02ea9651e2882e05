"""A first-order thermal model of a heater (hot end or bed), in simulated seconds and degrees C."""

from __future__ import annotations

import math
from dataclasses import dataclass

AMBIENT_C = 21.0


@dataclass
class Heater:
    """A heater whose temperature approaches its goal exponentially with time constant `tau_s`.

    The goal is the target while heating and the ambient temperature when the target is 0.
    `sim_time` is simulated seconds (the caller scales real time by the time scale).
    """

    tau_s: float
    temp: float = AMBIENT_C
    target: float = 0.0
    sim_time: float = 0.0

    def advance_to(self, sim_time: float) -> None:
        """Move the model on to `sim_time` (s); an infinite time jumps to the goal."""
        dt = sim_time - self.sim_time
        if dt <= 0:
            return
        goal = self.target if self.target > 0 else AMBIENT_C
        if math.isinf(dt):
            self.temp = goal
        else:
            self.temp = goal + (self.temp - goal) * math.exp(-dt / self.tau_s)
            self.sim_time = sim_time

    def set_target(self, target: float) -> None:
        """New target in degrees C (0 = off)."""
        self.target = max(0.0, target)

    def power(self) -> int:
        """Heater drive 0..127 as Marlin reports it after `@:`."""
        if self.target <= 0:
            return 0
        error = self.target - self.temp
        return max(0, min(127, round(127 * error / 10.0) + 20)) if error > -2 else 0

    def reset(self) -> None:
        """Power cycle: target off (the temperature stays: a hot block cools over time)."""
        self.target = 0.0
