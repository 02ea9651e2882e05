"""A Unicode braille canvas: 2x4 dots per character cell, for drawing polylines in a terminal."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

# Dot (dx, dy) inside a cell -> bit of the braille pattern (U+2800 + bits).
_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))  # [dy][dx]


class BrailleCanvas:
    """A grid of `cols` x `rows` character cells, each holding 2 x 4 braille dots.

    Dot coordinates run from (0, 0) at the top left to (2*cols-1, 4*rows-1). Each cell also keeps
    a "layer" number (the highest drawn into it) so that callers can colour what they drew last.
    """

    def __init__(self, cols: int, rows: int) -> None:
        self.cols = max(1, cols)
        self.rows = max(1, rows)
        self._cells = [[0] * self.cols for _ in range(self.rows)]
        self._tags = [[-1] * self.cols for _ in range(self.rows)]

    @property
    def width(self) -> int:
        """Width in dots."""
        return self.cols * 2

    @property
    def height(self) -> int:
        """Height in dots."""
        return self.rows * 4

    def dot(self, x: int, y: int, tag: int = 0) -> None:
        """Set the dot at (x, y) (ignored outside the canvas)."""
        if 0 <= x < self.width and 0 <= y < self.height:
            cy, cx = y // 4, x // 2
            self._cells[cy][cx] |= _BITS[y % 4][x % 2]
            if tag > self._tags[cy][cx]:
                self._tags[cy][cx] = tag

    def line(self, x0: float, y0: float, x1: float, y1: float, tag: int = 0) -> None:
        """Draw a straight line between two dot positions (DDA, rounded to dots)."""
        steps = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        for i in range(steps + 1):
            t = i / steps
            self.dot(round(x0 + (x1 - x0) * t), round(y0 + (y1 - y0) * t), tag)

    def rows_text(self) -> list[str]:
        """The canvas as one string per cell row (blank cells are spaces)."""
        return ["".join(chr(0x2800 + c) if c else " " for c in row) for row in self._cells]

    def tag_at(self, col: int, row: int) -> int:
        """The highest tag drawn into a cell (-1 when empty)."""
        return self._tags[row][col]


Point = Sequence[float]


def bounds(paths: Iterable[Sequence[Point]], ix: int, iy: int) -> tuple[float, float, float, float]:
    """(min_x, min_y, max_x, max_y) over the coordinates `ix`, `iy` of every point."""
    xs: list[float] = []
    ys: list[float] = []
    for path in paths:
        for p in path:
            xs.append(float(p[ix]))
            ys.append(float(p[iy]))
    if not xs:
        return (0.0, 0.0, 1.0, 1.0)
    return (min(xs), min(ys), max(xs), max(ys))


class Projector:
    """Maps model coordinates (u, v) onto canvas dots, same scale on both axes, centred.

    A terminal cell is about twice as tall as wide and a braille cell holds 2 x 4 dots, so one dot
    is roughly square. v grows upwards in the model and downwards on the canvas, so it is flipped.
    `stretch_v` exaggerates v (for a side view of a flat part).
    """

    def __init__(self, box: tuple[float, float, float, float], canvas: BrailleCanvas,
                 min_span: float = 1.0, stretch_v: float = 1.0) -> None:
        u0, v0, u1, v1 = box
        span_u = max(u1 - u0, min_span)
        span_v = max((v1 - v0) * stretch_v, min_span)
        self.scale = min((canvas.width - 1) / span_u, (canvas.height - 1) / span_v)
        self.stretch_v = stretch_v
        self.cu = (u0 + u1) / 2
        self.cv = (v0 + v1) / 2
        self.mid_x = (canvas.width - 1) / 2
        self.mid_y = (canvas.height - 1) / 2

    def __call__(self, u: float, v: float) -> tuple[float, float]:
        """Canvas dot position of model point (u, v)."""
        return ((u - self.cu) * self.scale + self.mid_x,
                self.mid_y - (v - self.cv) * self.scale * self.stretch_v)


def draw_paths(canvas: BrailleCanvas, paths: Iterable[Sequence[Point]], proj: Projector,
               ix: int, iy: int, tag: int = 0) -> None:
    """Draw every polyline of `paths` (points indexed by `ix`, `iy`) onto the canvas."""
    for path in paths:
        prev: tuple[float, float] | None = None
        for p in path:
            cur = proj(float(p[ix]), float(p[iy]))
            if prev is None:
                canvas.dot(round(cur[0]), round(cur[1]), tag)
            else:
                canvas.line(prev[0], prev[1], cur[0], cur[1], tag)
            prev = cur
