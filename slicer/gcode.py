"""G-code for Marlin from a Toolpath: vectorized formatting, header, templates, progress marks.

Conventions (the ones Cura writes and other tools read): absolute XYZ (G90) and *relative*
extrusion (M83, every E is the filament of that move; retraction is ``G1 E-<len>``), F in mm/min,
``;LAYER_COUNT:<n>``, ``;LAYER:<k>`` before each layer, ``;TYPE:<WALL-OUTER|WALL-INNER|FILL|SKIN>``
where the kind of extrusion changes, ``M73 P<percent> R<minutes left>`` at every layer, and a
``;FLAVOR:Marlin`` / ``;TIME:`` / ``;Filament used:`` header. Travels are G0, everything else G1.

The move lines are built as a byte matrix with numpy (digits by integer arithmetic, zero bytes
for what a line leaves out) and flattened in one go: no per-move Python formatting.

The profile's start, prime and end templates are filled with ``str.format_map``
(``{hotend_temp}``, ``{bed_temp}``, ``{x_min}`` .. ``{z_max}``, ``{z_top}``, ``{layer_count}``)
and checked: every move they make must stay inside the build volume.

Units: mm, mm/s (written as mm/min), s.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import SlicerInputError
from .profile import Profile
from .toolpath import EXTRUDING, TYPE_NAMES, MoveKind, Toolpath

FloatArray = NDArray[np.float64]
_CHUNK = 250_000  # moves formatted at once (bounds the temporary digit matrices)


def fixed_point_chars(values: NDArray[np.int64], decimals: int) -> NDArray[np.uint8]:
    """ASCII of fixed-point numbers ``values`` / 10^decimals as an (N, W) byte matrix.

    Leading zeros of the integer part and trailing zeros of the fraction are left out (zero
    bytes), and so is the point when the fraction is zero: 12.5 for 12500 at 3 decimals.
    """
    v = np.asarray(values, dtype=np.int64)
    a = np.abs(v)
    top = int(a.max()) if len(a) else 0
    n_dig = max(len(str(top)), decimals + 1)
    q = a.astype(np.int32) if top < 2**31 - 1 else a.copy()
    digits = np.empty((len(v), n_dig), dtype=np.uint8)
    for j in range(n_dig - 1, -1, -1):
        q, d = np.divmod(q, 10)
        digits[:, j] = d
    nonzero = digits != 0
    n_int = n_dig - decimals
    keep = np.empty(digits.shape, dtype=bool)
    # integer part: from the first non-zero digit on, and always the units digit
    np.logical_or.accumulate(nonzero[:, :n_int], axis=1, out=keep[:, :n_int])
    keep[:, n_int - 1] = True
    if decimals:
        # fraction: up to the last non-zero digit
        frac = np.logical_or.accumulate(nonzero[:, :n_int - 1:-1], axis=1)[:, ::-1]
        keep[:, n_int:] = frac
    chars = digits + np.uint8(48)
    chars[~keep] = 0
    out = np.zeros((len(v), n_dig + 2), dtype=np.uint8)
    out[:, 0] = np.where(v < 0, np.uint8(45), np.uint8(0))
    out[:, 1 : 1 + n_int] = chars[:, :n_int]
    if decimals:
        out[:, 1 + n_int] = np.where(keep[:, n_int], np.uint8(46), np.uint8(0))
        out[:, 2 + n_int :] = chars[:, n_int:]
    return out


def format_moves(toolpath: Toolpath) -> tuple[bytes, NDArray[np.int64]]:
    """The G-code lines of every move, and the byte offset where each move's line starts.

    Returns (text, starts) with starts (N-1 + 1,): starts[i] is the offset of move i's line
    (equal to starts[i+1] when the move writes no line), starts[-1] == len(text).
    """
    n = toolpath.n_moves
    if n == 0:
        return b"", np.zeros(1, dtype=np.int64)
    pos = np.round(toolpath.points * 1000.0).astype(np.int64)
    e_int = np.round(toolpath.e * 1e5).astype(np.int64)
    f_int = np.round(toolpath.feed * 60.0).astype(np.int64)
    kind = toolpath.kind
    change = pos[1:] != pos[:-1]
    change[0] = True  # the first move states where it goes
    travel = kind == MoveKind.TRAVEL
    has_e = (~travel) & (e_int != 0)
    writes = change.any(axis=1) | has_e
    # F is written where it differs from the last written line's F.
    idx = np.flatnonzero(writes)
    f_w = f_int[idx]
    has_f_w = np.ones(len(idx), dtype=bool)
    has_f_w[1:] = f_w[1:] != f_w[:-1]
    has_f = np.zeros(n, dtype=bool)
    has_f[idx] = has_f_w
    chunks: list[bytes] = []
    lengths = np.zeros(n, dtype=np.int64)
    # (label, decimals, value of each move, where it is written)
    fields: list[tuple[bytes, int, NDArray[np.int64], NDArray[np.bool_]]] = [
        (f" {name}".encode(), 3, pos[1:, axis], change[:, axis] & writes)
        for axis, name in enumerate("XYZ")]
    fields.append((b" E", 5, e_int, has_e))
    fields.append((b" F", 0, f_int, has_f))
    for lo in range(0, n, _CHUNK):
        hi = min(lo + _CHUNK, n)
        sl = slice(lo, hi)
        rows = hi - lo
        w = writes[sl]
        blocks: list[tuple[int, NDArray[np.bool_], bytes, NDArray[np.uint8]]] = []
        width = 3  # "G0"/"G1" and the newline
        for label, decimals, values, mask in fields:
            present = mask[sl]
            num = fixed_point_chars(values[sl][present], decimals)
            blocks.append((width, present, label, num))
            width += len(label) + num.shape[1]
        mat = np.zeros((rows, width), dtype=np.uint8)
        mat[w, 0] = ord("G")
        mat[w, 1] = np.where(travel[sl][w], ord("0"), ord("1"))
        for col, present, label, num in blocks:
            mat[present, col : col + len(label)] = np.frombuffer(label, dtype=np.uint8)
            mat[present, col + len(label) : col + len(label) + num.shape[1]] = num
        mat[w, width - 1] = ord("\n")
        nz = mat != 0
        lengths[sl] = nz.sum(axis=1)
        chunks.append(mat[nz].tobytes())
    starts = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=starts[1:])
    return b"".join(chunks), starts


class _Defaults(dict[str, Any]):
    def __init__(self, values: dict[str, Any], which: str) -> None:
        super().__init__(values)
        self.which = which

    def __missing__(self, key: str) -> Any:
        raise SlicerInputError(f"gcode.{self.which}: unknown placeholder {{{key}}} "
                               f"(known: {', '.join(sorted(self))})")


def fill_template(text: str, values: dict[str, Any], which: str) -> str:
    """A profile template with its placeholders filled (SlicerInputError on unknown ones)."""
    try:
        return text.format_map(_Defaults(values, which))
    except (ValueError, IndexError) as err:
        raise SlicerInputError(f"gcode.{which}: bad template ({err})") from None


_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


def template_positions(text: str, start: Sequence[float | None],
                       home: Sequence[float]) -> tuple[list[tuple[float | None, ...]],
                                                       tuple[float | None, ...]]:
    """Every XYZ position a G-code snippet moves to (None where unknown), and where it ends.

    Understands G0/G1 (absolute after G90, relative after G91), G28 (to ``home``) and G92.
    """
    cur: list[float | None] = list(start)
    relative = False
    seen: list[tuple[float | None, ...]] = []
    for raw in text.splitlines():
        line = raw.split(";", 1)[0].strip()
        if not line:
            continue
        words = {k.upper(): float(v) for k, v in _WORD.findall(line)}
        g = words.get("G")
        if g == 90:
            relative = False
        elif g == 91:
            relative = True
        elif g == 28:
            axes = [i for i, a in enumerate("XYZ") if a in words] or [0, 1, 2]
            for i in axes:
                cur[i] = home[i]
            seen.append(tuple(cur))
        elif g == 92:
            for i, a in enumerate("XYZ"):
                if a in words:
                    cur[i] = words[a]
        elif g in (0, 1):
            for i, a in enumerate("XYZ"):
                if a in words:
                    c = cur[i]
                    if relative:
                        cur[i] = None if c is None else c + words[a]
                    else:
                        cur[i] = words[a]
            seen.append(tuple(cur))
    return seen, tuple(cur)


def check_in_volume(positions: Sequence[Sequence[float | None]], profile: Profile,
                    which: str) -> None:
    """Raise SlicerInputError if any known coordinate lies outside the build volume."""
    vol = profile.build_volume
    for p in positions:
        for axis, rng in zip("xyz", (vol.x, vol.y, vol.z), strict=True):
            c = p["xyz".index(axis)]
            if c is not None and not (rng.min - 1e-6 <= c <= rng.max + 1e-6):
                raise SlicerInputError(
                    f"profile gcode.{which} moves outside the build volume for this part: "
                    f"{axis} {c:g} not in [{rng.min:g}, {rng.max:g}]")


def render(toolpath: Toolpath, profile: Profile, *, header: Sequence[str],
           move_times: FloatArray, template_values: dict[str, Any]) -> bytes:
    """The whole G-code file: header, start, prime, the layers, end.

    ``header`` lines are written as comments after the Cura-style header; ``move_times`` (N-1,)
    seconds per move feed ``;TIME:`` and the M73 marks.
    """
    vol = profile.build_volume
    home = (vol.x.min, vol.y.min, vol.z.min)
    start_t = fill_template(profile.gcode.start, template_values, "start")
    prime_t = fill_template(profile.gcode.prime, template_values, "prime")
    end_t = fill_template(profile.gcode.end, template_values, "end")
    seen, pos = template_positions(start_t, (None, None, None), home)
    check_in_volume(seen, profile, "start")
    seen, pos = template_positions(prime_t, pos, home)
    check_in_volume(seen, profile, "prime")
    last = tuple(float(c) for c in toolpath.points[-1]) if len(toolpath.points) else pos
    seen, _ = template_positions(end_t, last, home)
    check_in_volume(seen, profile, "end")

    total = float(np.sum(move_times))
    extruding = toolpath.extruding
    fil = float(np.sum(toolpath.e[extruding]))
    pts = toolpath.points[1:][extruding] if toolpath.n_moves else np.zeros((0, 3))
    lo = pts.min(axis=0) if len(pts) else np.zeros(3)
    hi = pts.max(axis=0) if len(pts) else np.zeros(3)
    n_layers = len(toolpath.layer_offsets)
    head = [
        ";FLAVOR:Marlin",
        f";TIME:{round(total)}",
        f";Filament used: {fil / 1000.0:.5f}m",
        f";Layer height: {template_values.get('layer_height', profile.layer_height)}",
        f";MINX:{lo[0]:.3f}", f";MINY:{lo[1]:.3f}", f";MINZ:{lo[2]:.3f}",
        f";MAXX:{hi[0]:.3f}", f";MAXY:{hi[1]:.3f}", f";MAXZ:{hi[2]:.3f}",
        *[f";{h}" for h in header],
    ]
    out: list[bytes] = ["\n".join(head).encode() + b"\n"]
    out.append(b";START\n" + start_t.rstrip("\n").encode() + b"\n")
    out.append(b"G90\nM83 ; relative extrusion: each E is the filament of its own move\n")
    if prime_t.strip():
        out.append(b";PRIME\n" + prime_t.rstrip("\n").encode() + b"\n")
    out.append(f";LAYER_COUNT:{n_layers}\n".encode())

    if len(toolpath.points):
        x, y, z = (float(c) for c in toolpath.points[0])
        travel_f = round(profile.speeds.travel * 60.0)
        out.append(f"G0 X{x:.3f} Y{y:.3f} Z{z:.3f} F{travel_f} ; to the start, above the first "
                   "point\n".encode())
    text, starts = format_moves(toolpath)
    marks = _marks(toolpath, move_times, total)
    cursor = 0
    for move, mark in marks:
        off = int(starts[move])
        out.append(text[cursor:off])
        out.append(mark.encode())
        cursor = off
    out.append(text[cursor:])
    out.append(b"M73 P100 R0\n;END\n" + end_t.rstrip("\n").encode() + b"\n")
    return b"".join(out)


def _marks(toolpath: Toolpath, move_times: FloatArray, total: float) -> list[tuple[int, str]]:
    """(move index, comment lines) to insert before those moves: layers, M73, types."""
    n = toolpath.n_moves
    if n == 0:
        return []
    layer = toolpath.layer
    # every layer gets its mark (one with nothing to print too), where its first move is
    n_layers = max(len(toolpath.layer_offsets), int(layer.max()) + 1)
    new_layer = np.searchsorted(layer, np.arange(n_layers), side="left")
    elapsed = np.concatenate([[0.0], np.cumsum(move_times)])
    marks: list[tuple[int, int, str]] = []
    for k, i in enumerate(new_layer.tolist()):
        done = elapsed[i]
        pct = math.floor(100.0 * done / total) if total > 0 else 0
        left = max(math.ceil((total - done) / 60.0), 0)
        marks.append((i, 0, f";LAYER:{k}\nM73 P{pct} R{left}\n"))
    ext = np.flatnonzero(np.isin(toolpath.kind, EXTRUDING))
    if len(ext):
        ek = toolpath.kind[ext]
        lay = layer[ext]
        first = np.r_[True, (ek[1:] != ek[:-1]) | (lay[1:] != lay[:-1])]
        for i, kk in zip(ext[first].tolist(), ek[first].tolist(), strict=True):
            marks.append((i, 1, f";TYPE:{TYPE_NAMES[MoveKind(kk)]}\n"))
    marks.sort()
    return [(i, text) for i, _, text in marks]
