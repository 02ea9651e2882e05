"""The G-code writer: number formatting, file structure, progress marks, build volume."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from slicing_parts import export, paper_block

from camber.host.profiles import load
from camber.slicer.errors import SlicerInputError
from camber.slicer.gcode import fill_template, fixed_point_chars, format_moves
from camber.slicer.pipeline import SliceResult, SliceSettings, gcode_bytes, slice_model
from camber.slicer.toolpath import MoveKind, Toolpath

PROFILE = load("marlin-generic")


def _text(chars: np.ndarray) -> list[str]:
    return [bytes(row[row != 0]).decode() for row in chars]


def _reference(v: float, decimals: int) -> str:
    s = f"{v:.{decimals}f}"
    if "." in s:
        s = s.rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


@pytest.mark.parametrize("decimals", [0, 3, 5])
def test_fixed_point_matches_python_formatting(decimals: int) -> None:
    rng = np.random.default_rng(1)
    ints = np.concatenate([rng.integers(-10**9, 10**9, 2000), [0, 1, -1, 10, 100, 10**decimals]])
    got = _text(fixed_point_chars(ints, decimals))
    want = [_reference(i / 10**decimals, decimals) for i in ints.tolist()]
    assert got == want


def test_format_moves_writes_only_what_changes() -> None:
    pts = np.array([[0, 0, 1.0], [0, 0, 0.2], [10, 0, 0.2], [10, 0, 0.2], [10, 0, 0.2],
                    [10, 5.5, 0.2]])
    kind = np.array([MoveKind.TRAVEL, MoveKind.FILL, MoveKind.RETRACT, MoveKind.UNRETRACT,
                     MoveKind.TRAVEL], dtype=np.int8)
    tp = Toolpath(pts, kind, np.zeros(5, dtype=np.int32), np.array([0, 0.33, -0.8, 0.8, 0]),
                  np.array([10, 30, 35, 35, 120.0]))
    text, starts = format_moves(tp)
    assert text.decode().splitlines() == [
        "G0 X0 Y0 Z0.2 F600", "G1 X10 E0.33 F1800", "G1 E-0.8 F2100", "G1 E0.8",
        "G0 Y5.5 F7200"]
    assert starts[-1] == len(text)


def test_templates_fill_and_refuse_unknown_placeholders() -> None:
    assert fill_template("M104 S{hotend_temp}", {"hotend_temp": "210"}, "start") == "M104 S210"
    with pytest.raises(SlicerInputError, match=r"gcode.end: unknown placeholder \{nope\}"):
        fill_template("G1 Z{nope}", {"z_max": "250"}, "end")


@pytest.fixture(scope="module")
def result(tmp_path_factory: pytest.TempPathFactory) -> SliceResult:
    d = tmp_path_factory.mktemp("g")
    path = export(paper_block(top=6.0, lx=20.0, ly=12.0), d, "block")
    return slice_model(path, PROFILE, SliceSettings(surface="quadratic:A=-0.02,B=0"))


class _Machine:
    """A small G-code interpreter (independent of the writer) for absolute XYZ and E mode."""

    def __init__(self, home: tuple[float, float, float]) -> None:
        self.pos: list[float | None] = [None, None, None]
        self.relative = False
        self.relative_e = False
        self.home = home
        self.visited: list[tuple[float | None, ...]] = []

    def run(self, line: str) -> float:
        code = line.split(";", 1)[0].strip()
        if not code:
            return 0.0
        words = dict(re.findall(r"([A-Z])([-0-9.]+)", code))
        g = words.get("G")
        m = words.get("M")
        e = 0.0
        if m == "83":
            self.relative_e = True
        elif m == "82":
            self.relative_e = False
        if g == "90":
            self.relative = False
        elif g == "91":
            self.relative = True
        elif g == "28":
            self.pos = list(self.home)
        elif g in ("0", "1"):
            for i, a in enumerate("XYZ"):
                if a in words:
                    cur = self.pos[i]
                    v = float(words[a])
                    self.pos[i] = (cur + v if cur is not None else None) if self.relative else v
            if "E" in words:
                e = float(words["E"])
            self.visited.append(tuple(self.pos))
        return e


def test_gcode_structure(result: SliceResult) -> None:
    text = gcode_bytes(result).decode()
    lines = text.splitlines()
    assert lines[0] == ";FLAVOR:Marlin"
    head = "\n".join(lines[:40])
    for key in (";TIME:", ";Filament used:", ";Layer height: 0.2", ";camber surface: quadratic:",
                ";camber placement:", ";camber settings:", ";camber stats:"):
        assert key in head, key
    first_layer = lines.index(";LAYER:0")
    prime = lines.index(";PRIME")
    start = lines.index(";START")
    assert start < prime < first_layer
    assert "M83" in lines[start:first_layer]
    layers = [int(x[7:]) for x in lines if x.startswith(";LAYER:")]
    n = result.stats["layers"]
    assert layers == list(range(n))
    assert f";LAYER_COUNT:{n}" in lines
    # M73 right after each ;LAYER:, progress up and time left down
    m73 = [lines[i + 1] for i, x in enumerate(lines) if x.startswith(";LAYER:")]
    p = [int(re.match(r"M73 P(\d+) R(\d+)$", x).group(1)) for x in m73]  # type: ignore[union-attr]
    r = [int(re.match(r"M73 P(\d+) R(\d+)$", x).group(2)) for x in m73]  # type: ignore[union-attr]
    assert p == sorted(p) and r == sorted(r, reverse=True) and p[0] == 0 and p[-1] <= 100
    assert "M73 P100 R0" in lines
    types = {x[6:] for x in lines if x.startswith(";TYPE:")}
    assert types == {"WALL-OUTER", "WALL-INNER", "FILL", "SKIN"}
    # every extruding line of a layer comes after a ;TYPE: in the same layer
    current_type = None
    for x in lines[first_layer:lines.index(";END")]:
        if x.startswith(";LAYER:"):
            current_type = None
        elif x.startswith(";TYPE:"):
            current_type = x
        elif x.startswith(("G1 X", "G1 Y", "G1 Z")) and " E" in x:
            assert current_type is not None, x


def test_every_move_stays_in_the_build_volume_and_matches_the_toolpath(
        result: SliceResult) -> None:
    text = gcode_bytes(result).decode()
    vol = PROFILE.build_volume
    machine = _Machine((vol.x.min, vol.y.min, vol.z.min))
    e_layers = 0.0
    in_layers = False
    positions = []
    for x in text.splitlines():
        if x == ";LAYER:0":
            in_layers = True
        if x == ";END":
            in_layers = False
        e = machine.run(x)
        if in_layers and x.startswith(("G0", "G1")):
            e_layers += e
            positions.append(tuple(machine.pos))
    assert machine.relative_e
    for p in machine.visited:
        for c, rng in zip(p, (vol.x, vol.y, vol.z), strict=True):
            assert c is None or rng.min <= c <= rng.max, p
    # relative E: the sum over the layers is the toolpath's filament
    tp = result.toolpath
    assert e_layers == pytest.approx(float(tp.e.sum()), rel=1e-4)
    # the positions the G-code reaches are the toolpath's (to the micron written)
    got = np.array(positions, dtype=float)
    want = np.unique(np.round(tp.points[1:], 3), axis=0)
    assert np.isin(np.round(got, 3).view([("", float)] * 3),
                   want.view([("", float)] * 3)).all()
    assert len(got) > 0.9 * len(np.unique(np.round(tp.points[1:], 3), axis=0))


def test_end_gcode_outside_the_volume_is_refused(tmp_path: Path) -> None:
    path = export(trimesh.creation.box((10.0, 10.0, 248.0)), tmp_path, "tall")
    r = slice_model(path, PROFILE, SliceSettings(layer_height=0.4, infill=0.0, perimeters=1,
                                                 top_layers=0, bottom_layers=0))
    with pytest.raises(SlicerInputError, match=r"gcode.end moves outside the build volume"):
        gcode_bytes(r)


def test_forced_header(result: SliceResult) -> None:
    text = gcode_bytes(result, forced=True).decode()
    assert "FORCED" not in text  # nothing to force: the report is clean
    assert result.report.ok
