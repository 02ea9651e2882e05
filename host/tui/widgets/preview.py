"""The current layer: a top view of its toolpath and a side view of the curved layers so far.

Drawn with Unicode braille dots from the polylines of `GET /api/jobs/{id}/preview?layer=K`. The
widget keeps the polylines of the layers it has fetched (a cache of answers, not printer state).
"""

from __future__ import annotations

from collections.abc import Sequence

from rich.console import Group, RenderableType
from rich.text import Text
from textual.widget import Widget

from .canvas import BrailleCanvas, Projector, bounds, draw_paths

Paths = list[list[Sequence[float]]]

MAX_POINTS = 6000  # per layer kept for drawing; a terminal shows far fewer dots than that

CURRENT_STYLE = "bold #ffb000"
EARLIER_STYLE = "#5f87af"


class LayerPreview(Widget):
    """Top view (XY) of the current layer and side view (XZ) of the layers fetched so far."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.job_id: object = None
        self.current_layer: int | None = None
        self.layer_count: int | None = None
        self.cached: dict[int, Paths] = {}
        self.note = "no job"

    def on_mount(self) -> None:
        """Titled border."""
        self.border_title = "Layer preview"

    def set_job(self, job_id: object) -> None:
        """Start over for another job (drops the cached layers)."""
        if job_id != self.job_id:
            self.job_id = job_id
            self.cached.clear()
            self.current_layer = None
            self.layer_count = None
            self.note = "no job" if job_id is None else "waiting for a layer…"
            self.refresh()

    def add_layer(self, layer: int, paths: Paths) -> None:
        """Keep the polylines of `layer` (thinned to MAX_POINTS) without making it current."""
        paths = [p for p in paths if len(p) > 0]
        total = sum(len(p) for p in paths)
        if total > MAX_POINTS:
            step = total // MAX_POINTS + 1
            paths = [[*p[:-1:step], p[-1]] for p in paths]
        self.cached[layer] = paths
        self.refresh()

    def set_layer(self, layer: int, paths: Paths, layer_count: int | None = None) -> None:
        """Add the polylines of `layer` and make it the current one."""
        self.add_layer(layer, paths)
        self.current_layer = layer
        if layer_count is not None:
            self.layer_count = layer_count
        self.note = ""
        self.refresh()

    def set_note(self, note: str) -> None:
        """Show `note` instead of a drawing (no preview available, error...)."""
        self.note = note
        self.refresh()

    def _stretch(self, cols: int, rows: int) -> float:
        """Vertical exaggeration of the side view: fill its box up to 4x (a part is usually
        much wider than its curvature is tall), 1 when it already fills it."""
        if self.current_layer is None:
            return 1.0
        below = [p for k, ps in self.cached.items() if k <= self.current_layer for p in ps]
        x0, z0, x1, z1 = bounds(below, 0, 2)
        if x1 - x0 <= 0 or z1 - z0 <= 0:
            return 1.0
        fit = ((rows * 4 - 1) / (z1 - z0)) / ((cols * 2 - 1) / (x1 - x0))
        return float(min(4.0, max(1.0, int(fit * 2) / 2)))

    def _view(self, cols: int, rows: int, side: bool, stretch: float = 1.0) -> list[Text]:
        canvas = BrailleCanvas(cols, rows)
        if self.current_layer is None:
            return [Text(r) for r in canvas.rows_text()]
        current = self.cached.get(self.current_layer, [])
        if not side:  # top view: the current layer, scaled to every layer's XY extent
            box = bounds((p for ps in self.cached.values() for p in ps), 0, 1)
            proj = Projector(box, canvas)
            draw_paths(canvas, current, proj, 0, 1, tag=1)
        else:  # side view: every fetched layer up to the current one, current on top
            below = [k for k in sorted(self.cached) if k <= self.current_layer]
            box = bounds((p for k in below for p in self.cached[k]), 0, 2)
            proj = Projector(box, canvas, stretch_v=stretch)
            for k in below:
                tag = 1 if k == self.current_layer else 0
                draw_paths(canvas, self.cached[k], proj, 0, 2, tag=tag)
        out = []
        for r, row in enumerate(canvas.rows_text()):
            t = Text(no_wrap=True)
            for c, ch in enumerate(row):
                tag = canvas.tag_at(c, r)
                t.append(ch, CURRENT_STYLE if tag == 1 else EARLIER_STYLE if tag == 0 else "")
            out.append(t)
        return out

    def render(self) -> RenderableType:
        """Top and side view side by side (stacked when very narrow), under a caption."""
        width, height = self.content_size.width, self.content_size.height
        if self.current_layer is None or width < 8 or height < 3:
            return Text(self.note, style="dim")
        n = f" of {self.layer_count}" if self.layer_count else ""
        rows = height - 1
        if width >= 30:
            half = (width - 1) // 2
            stretch = self._stretch(width - 1 - half, rows)
            top = self._view(half, rows, side=False)
            side = self._view(width - 1 - half, rows, side=True, stretch=stretch)
            lines = [Text.assemble(a, Text("│", "dim"), b) for a, b in zip(top, side, strict=True)]
        else:
            top_rows = max(1, rows * 2 // 3)
            stretch = self._stretch(width, rows - top_rows)
            top = self._view(width, top_rows, side=False)
            side = self._view(width, rows - top_rows, side=True, stretch=stretch)
            lines = [*top, *side]
        z = "" if stretch == 1.0 else f", z x{stretch:g}"
        caption = Text.assemble((f"layer {self.current_layer + 1}{n}", "bold"),
                                (f"  top │ side (x-z{z})", "dim"), no_wrap=True,
                                overflow="ellipsis")
        return Group(caption, *lines)
