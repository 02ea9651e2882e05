"""Hotend and bed temperatures: the reading, the target and a live graph of the last minutes."""

from __future__ import annotations

from collections import deque

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import Static

from ..model import Heater, fmt_temp
from .graph import TempGraph

HISTORY = 240  # samples kept per heater (one a second: four minutes)


class TemperaturePanel(Vertical):
    """Two heaters, each a line of text and a sparkline graph of its recent readings."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.history: dict[str, deque[float]] = {
            "hotend": deque(maxlen=HISTORY), "bed": deque(maxlen=HISTORY)}
        self.latest: dict[str, Heater] = {"hotend": Heater(), "bed": Heater()}

    def compose(self) -> ComposeResult:
        """A label and a graph per heater."""
        for name, color in (("hotend", "#ff8700"), ("bed", "#5fafff")):
            yield Static(self._label(name), id=f"{name}-label", classes="heater-label")
            yield TempGraph(color, id=f"{name}-graph", classes="heater-graph")

    def on_mount(self) -> None:
        """Titled border."""
        self.border_title = "Temperatures"

    def _label(self, name: str) -> str:
        title = "Hotend" if name == "hotend" else "Bed   "
        return f"{title} {fmt_temp(self.latest[name])}"

    def show(self, hotend: Heater, bed: Heater) -> None:
        """Update the readings shown in the labels (the graph moves on `sample`)."""
        self.latest = {"hotend": hotend, "bed": bed}
        for name in ("hotend", "bed"):
            self.query_one(f"#{name}-label", Static).update(self._label(name))
            self._draw(name)

    def _draw(self, name: str) -> None:
        self.query_one(f"#{name}-graph", TempGraph).set_data(self.history[name],
                                                             self.latest[name].target)

    def sample(self) -> None:
        """Append the latest readings to the graphs (called at a steady rate)."""
        for name in ("hotend", "bed"):
            actual = self.latest[name].actual
            if actual is None:
                continue
            self.history[name].append(actual)
            self._draw(name)

    def load_history(self, hotend: list[float], bed: list[float]) -> None:
        """Replace the graphs' history (used by tests and on a fresh start)."""
        for name, values in (("hotend", hotend), ("bed", bed)):
            self.history[name] = deque(values, maxlen=HISTORY)
            self._draw(name)
