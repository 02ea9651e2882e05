"""Layer previews read back from a G-code file: the extrusion polylines of one layer section
(`;LAYER:K`, or PrusaSlicer's `;LAYER_CHANGE`), as 3-D points (mm), for
`GET /api/jobs/{id}/preview?layer=K`.

One pass indexes the file (byte offset of each layer and the machine state there: position,
absolute or relative moves and extrusion), so a preview reads only its own layer. The index is
cached per file (path, size, mtime). Pure Python, no numpy: it runs in the daemon's loop and a
layer is small.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .jobfile import _LAYER_RE  # the streamer's layer mark: one parser for both

_WORD = re.compile(r"([A-Za-z])([-+]?(?:\d+\.?\d*|\.\d+))")
MAX_POINTS = 50_000  # per layer returned; denser layers are thinned evenly


@dataclass(frozen=True)
class _State:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    e: float = 0.0
    relative: bool = False
    relative_e: bool = False


@dataclass(frozen=True)
class _Layer:
    number: int
    offset: int
    state: _State


@dataclass(frozen=True)
class LayerIndex:
    """Where each layer starts in the file."""

    path: Path
    layers: tuple[_Layer, ...]
    end: int


_cache: dict[tuple[str, int, int], LayerIndex] = {}


def _step(state: _State, line: str) -> tuple[_State, bool]:
    """Apply one G-code line; returns the new state and whether it was an extruding move."""
    cmd = line.split(";", 1)[0].strip()
    if not cmd:
        return state, False
    words = {k.upper(): float(v) for k, v in _WORD.findall(cmd)}
    head = cmd.split(None, 1)[0].upper()
    if head in ("G90",):
        return replace(state, relative=False, relative_e=False), False
    if head == "G91":
        return replace(state, relative=True, relative_e=True), False
    if head == "M82":
        return replace(state, relative_e=False), False
    if head == "M83":
        return replace(state, relative_e=True), False
    if head == "G92":
        return replace(state, x=words.get("X", state.x), y=words.get("Y", state.y),
                       z=words.get("Z", state.z), e=words.get("E", state.e)), False
    if head not in ("G0", "G1", "G00", "G01"):
        return state, False
    def axis(letter: str, cur: float) -> float:
        if letter not in words:
            return cur
        return cur + words[letter] if state.relative else words[letter]

    x, y, z = axis("X", state.x), axis("Y", state.y), axis("Z", state.z)
    e = state.e
    extruding = False
    if "E" in words:
        de = words["E"] if state.relative_e else words["E"] - state.e
        e = state.e + de
        moved = (x, y, z) != (state.x, state.y, state.z)
        extruding = de > 0 and moved and head in ("G1", "G01")
    return replace(state, x=x, y=y, z=z, e=e), extruding


def layer_mark(line: str, previous: int) -> int | None:
    """The layer number a comment line starts, read as the streamer reads it
    (host/jobfile.py: `;LAYER:<k>` from Cura and camber, `;LAYER_CHANGE` from PrusaSlicer, which
    counts on from `previous`), or None for any other line."""
    if not line.startswith(";"):
        return None
    m = _LAYER_RE.match(line)
    if m:
        return int(m.group(1))
    if line.startswith(";LAYER_CHANGE"):
        return previous + 1
    return None


def index(path: str | Path) -> LayerIndex:
    """Index the layer sections of a G-code file (`;LAYER:K` or `;LAYER_CHANGE` marks; cached
    while the file is unchanged)."""
    p = Path(path)
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    found = _cache.get(key)
    if found is not None:
        return found
    layers: list[_Layer] = []
    state = _State()
    offset = 0
    with p.open("rb") as f:
        for raw in f:
            line = raw.decode("ascii", "replace")
            number = layer_mark(line, layers[-1].number if layers else -1)
            if number is not None:
                layers.append(_Layer(number, offset, state))
            else:
                state, _ = _step(state, line)
            offset += len(raw)
    result = LayerIndex(p, tuple(layers), offset)
    if len(_cache) > 16:
        _cache.clear()
    _cache[key] = result
    return result


def layer_paths(path: str | Path, layer: int) -> dict[str, Any]:
    """`{"layer": K, "layer_count": n, "paths": [[[x, y, z], ...], ...]}` for the layer at
    position K of the file (0-based); IndexError when there is no such layer."""
    idx = index(path)
    if not 0 <= layer < len(idx.layers):
        raise IndexError(f"no layer {layer} (the file has {len(idx.layers)})")
    start = idx.layers[layer]
    end = idx.layers[layer + 1].offset if layer + 1 < len(idx.layers) else idx.end
    state = start.state
    paths: list[list[list[float]]] = []
    current: list[list[float]] | None = None
    with Path(path).open("rb") as f:
        f.seek(start.offset)
        data = f.read(end - start.offset)
    for raw in data.decode("ascii", "replace").splitlines():
        if raw.startswith(";"):
            continue
        before = state
        state, extruding = _step(state, raw)
        if extruding:
            if current is None or current[-1] != [before.x, before.y, before.z]:
                current = [[before.x, before.y, before.z]]
                paths.append(current)
            current.append([state.x, state.y, state.z])
        elif (state.x, state.y, state.z) != (before.x, before.y, before.z):
            current = None
    total = sum(len(p) for p in paths)
    if total > MAX_POINTS:
        keep = max(2, total // MAX_POINTS + 1)
        paths = [[p[0], *p[1:-1][::keep], p[-1]] if len(p) > 2 else p for p in paths]
    return {"layer": layer, "layer_count": len(idx.layers), "paths": paths}
