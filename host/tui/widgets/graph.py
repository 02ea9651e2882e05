"""A temperature graph on a fixed scale (0 to just above the target or the highest reading), so
that a steady 210 °C reads as hot, not as the bottom of an auto-scaled sparkline. The target is
drawn as a dim line across the graph."""

from __future__ import annotations

from collections.abc import Sequence

from rich.console import RenderableType
from rich.text import Text
from textual.widget import Widget

_BLOCKS = " ▁▂▃▄▅▆▇█"


def graph_rows(values: Sequence[float], target: float | None, cols: int, rows: int,
               floor: float = 0.0) -> tuple[list[str], int | None, float]:
    """The graph as `rows` strings of `cols` cells (newest sample at the right), the row index
    of the target line (None when there is none) and the top of the scale."""
    values = list(values)[-cols:] if cols > 0 else []
    top = max([50.0, *(v for v in values), *([target] if target else [])]) * 1.05
    span = max(top - floor, 1e-9)
    levels = rows * 8
    grid = [[" "] * cols for _ in range(rows)]
    start = cols - len(values)
    for i, v in enumerate(values):
        h = round(max(0.0, min(1.0, (v - floor) / span)) * levels)
        for r in range(rows):  # r = 0 is the bottom row
            fill = min(8, max(0, h - r * 8))
            grid[rows - 1 - r][start + i] = _BLOCKS[fill]
    target_row = None
    if target:
        level = (target - floor) / span * rows
        target_row = rows - 1 - min(rows - 1, int(level))
    return ["".join(row) for row in grid], target_row, top


class TempGraph(Widget):
    """The readings of one heater over time, with its target."""

    DEFAULT_CSS = "TempGraph { height: 1; }"

    def __init__(self, color: str, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.color = color
        self.values: list[float] = []
        self.target: float | None = None

    def set_data(self, values: Sequence[float], target: float | None) -> None:
        """Show `values` (oldest first) against `target`."""
        self.values = list(values)
        self.target = target
        self.refresh()

    def render(self) -> RenderableType:
        """Block columns, the target row marked where no bar covers it."""
        cols, rows = self.content_size.width, max(1, self.content_size.height)
        lines, target_row, _ = graph_rows(self.values, self.target, cols, rows)
        out = Text(no_wrap=True)
        for r, line in enumerate(lines):
            for ch in line:
                if ch == " " and r == target_row and rows > 1:
                    out.append("╌", "dim")
                else:
                    out.append(ch, self.color)
            if r < len(lines) - 1:
                out.append("\n")
        return out
