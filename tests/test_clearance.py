"""Clearance check: synthetic heads and surfaces whose collision limits are known by hand."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike, NDArray

from camber.host import profiles
from camber.slicer.clearance import CheckReport, Violation, check_toolpath, merge_runs
from camber.slicer.head import HeadModel
from camber.slicer.profile import HeadGeometry, Profile
from camber.slicer.surfaces import Planar
from camber.slicer.toolpath import MoveKind, Toolpath

TOL = 0.05
W = 0.48  # marlin-generic's line width (1.2 x 0.4)


@dataclass(frozen=True)
class Tilt:
    """A uniform slope S = g (x - x0): the surface the hand-known limits are about."""

    g: float
    x0: float = 110.0

    def height(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        xa, _ = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(self.g * (xa - self.x0), dtype=float)

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64],
                                                             NDArray[np.float64]]:
        xa, _ = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.full(xa.shape, self.g), np.zeros(xa.shape)

    @property
    def max_second_derivative(self) -> float:
        return 0.0

    def spec(self) -> str:
        return f"tilt:{self.g:g}"


def tilt(deg: float) -> Tilt:
    return Tilt(math.tan(math.radians(deg)))


def make_toolpath(points: list[tuple[float, float, float]], kinds: list[int],
                  layers: list[int]) -> Toolpath:
    n = len(points) - 1
    kind = np.asarray(kinds, dtype=np.int8)
    e = np.where(np.isin(kind, [MoveKind.TRAVEL]), 0.0, 0.05)
    return Toolpath(np.asarray(points, dtype=float), kind, np.asarray(layers, dtype=np.int32),
                    e, np.full(n, 30.0))


def raster(surface: Tilt | Planar, n_layers: int = 3, size: float = 26.0, h: float = 0.2,
           cx: float = 110.0, cy: float = 110.0, base: float = 15.0) -> Toolpath:
    """Raster layers on `surface` + c_k: lines along y, w apart, printed from high x to low
    x, so the material uphill of every point (for a positive slope) is already laid."""
    xs = np.arange(cx + size / 2, cx - size / 2 - 1e-9, -W)
    pts: list[tuple[float, float, float]] = []
    kinds: list[int] = []
    layers: list[int] = []
    for k in range(n_layers):
        c = base + h * (k + 1)
        for i, x in enumerate(xs):
            ya, yb = (cy - size / 2, cy + size / 2) if i % 2 == 0 else (cy + size / 2,
                                                                        cy - size / 2)
            for y in (ya, yb):
                pts.append((float(x), float(y), float(surface.height(x, y)) + c))
    n = len(pts) - 1
    per = 2 * len(xs)
    for m in range(n):
        layers.append(m // per)
        # within a line: extrude; between lines (and layers): a short step, also extruded
        # except for the move up to the next layer (a travel)
        kinds.append(MoveKind.TRAVEL if (m + 1) % per == 0 else MoveKind.FILL)
    return make_toolpath(pts, kinds, layers)


def with_head(points: list[tuple[float, float]], gantry: float | None = None,
              base: str = "marlin-generic") -> Profile:
    prof = profiles.load(base)
    return prof.model_copy(update={"head": HeadGeometry(profile=points, gantry_height=gantry)})


@pytest.fixture(scope="module")
def marlin() -> Profile:
    return profiles.load("marlin-generic")


def worst(report: CheckReport, *names: str) -> Violation:
    cands = [v for v in report.violations if not names or v.what in names]
    assert cands, report.lines()
    return max(cands, key=lambda v: v.amount)


# -- the head model ----------------------------------------------------------------------

def test_marlin_head_limit_is_the_hex_and_block(marlin: Profile) -> None:
    head = HeadModel.from_profile(marlin)
    assert head.names == ("nozzle cone", "nozzle hex", "heater block")
    assert head.exempt == pytest.approx(0.5 + W)
    # hand: atan(2/4) = atan(6/12) = 26.57 deg; with the tolerance the block limits: 6.05 / 12
    assert head.uniform_slope_limit_deg(TOL) == pytest.approx(math.degrees(math.atan(6.05 / 12)))
    u = head.underside(np.array([0.5, 1.0, 2.5, 3.9, 4.0, 4.1, 12.0, 12.1]))
    assert np.isinf(u[0])  # exempt: the bead and its neighbour
    assert u[1:].tolist() == pytest.approx([0.5, 2.0, 2.0, 2.0, 6.0, 6.0, 25.0])


# -- a cone of known angle ------------------------------------------------------------------

CONE = [(0.0, 0.0), (10.0, 10.0 * math.tan(math.radians(30)))]  # a 30-degree cone, 10 mm


def test_cone_just_inside_passes_exactly_too() -> None:
    prof = with_head(CONE)
    limit = math.degrees(math.atan(math.tan(math.radians(30)) + TOL / 10))
    assert HeadModel.from_profile(prof).uniform_slope_limit_deg(TOL) == pytest.approx(limit)
    s = tilt(28.5)
    assert check_toolpath(raster(s), prof, s).ok
    forced = check_toolpath(raster(s), prof, s, force_exact=True)
    assert forced.ok, forced.lines()
    assert forced.summary["exact_moves"] == raster(s).n_moves


def test_cone_just_outside_fails_by_the_hand_amount() -> None:
    prof = with_head(CONE)
    s = tilt(31.5)
    rep = check_toolpath(raster(s), prof, s)
    assert not rep.ok
    v = worst(rep)
    assert v.what == "nozzle cone" and v.unit == "mm"
    # material up to 10 mm uphill: 10 (tan 31.5 - tan 30) = 0.354 mm (lines are 0.48 apart)
    hand = 10 * (math.tan(math.radians(31.5)) - math.tan(math.radians(30)))
    assert hand - 0.03 < v.amount < hand + 0.01
    assert v.layer >= 0 and 95 <= v.x <= 125 and 95 <= v.y <= 125


# -- a block-height limit -----------------------------------------------------------------

BLOCK = [(0.5, 0.0), (0.5, 3.0), (8.0, 3.0)]  # a flat block 3 mm up, out to 8 mm


def test_block_height_limit() -> None:
    prof = with_head(BLOCK)
    head = HeadModel.from_profile(prof)
    assert head.names == ("heater block",)
    assert head.uniform_slope_limit_deg(TOL) == pytest.approx(math.degrees(math.atan(3.05 / 8)))
    inside, outside = tilt(19.5), tilt(22.5)
    assert check_toolpath(raster(inside), prof, inside, force_exact=True).ok
    rep = check_toolpath(raster(outside), prof, outside)
    v = worst(rep)
    assert v.what == "heater block"
    assert v.amount == pytest.approx(8 * math.tan(math.radians(22.5)) - 3.0, abs=0.04)


def test_marlin_slope_inside_and_outside(marlin: Profile) -> None:
    inside, outside = tilt(25.5), tilt(28.0)
    assert check_toolpath(raster(inside), marlin, inside, force_exact=True).ok
    rep = check_toolpath(raster(outside), marlin, outside)
    assert not rep.ok
    assert worst(rep).what == "heater block"
    assert worst(rep).amount == pytest.approx(12 * math.tan(math.radians(28)) - 6, abs=0.04)


def test_hex_limit_with_a_higher_block() -> None:
    """With the heater block 8 mm up the nozzle hex (2 mm up at 4 mm out) limits: 27.1 deg."""
    prof = with_head([(0.5, 0.0), (2.5, 2.0), (4.0, 2.0), (4.0, 8.0), (12.0, 8.0)])
    assert HeadModel.from_profile(prof).uniform_slope_limit_deg(TOL) == pytest.approx(
        math.degrees(math.atan(2.05 / 4)))
    inside, outside = tilt(26.0), tilt(29.0)
    assert check_toolpath(raster(inside), prof, inside, force_exact=True).ok
    v = worst(check_toolpath(raster(outside), prof, outside))
    assert v.what == "nozzle hex"
    assert v.amount == pytest.approx(4 * math.tan(math.radians(29)) - 2, abs=0.04)


def _hand_amount(head: HeadModel, deg: float) -> float:
    """Worst interference of a uniform slope printed as lines W apart (hand formula)."""
    r = np.arange(1, 40) * W
    r = r[(r >= head.exempt) & (r <= head.radius + 1e-9)]
    return float(np.max(r * math.tan(math.radians(deg)) - head.underside(r)))


@settings(max_examples=8, deadline=None)
@given(st.floats(min_value=8.0, max_value=40.0))
def test_heightmap_agrees_with_closed_form(deg: float) -> None:
    prof = profiles.load("marlin-generic")
    head = HeadModel.from_profile(prof)
    s = tilt(deg)
    tp = raster(s, n_layers=2, size=27.0)
    hand = _hand_amount(head, deg)
    rep = check_toolpath(tp, prof, s, force_exact=True)
    if hand < TOL - 0.02:
        assert rep.ok, (deg, hand, rep.lines())
        assert check_toolpath(tp, prof, s).ok  # and the closed form alone passes it
    elif hand > TOL + 0.02:
        assert not rep.ok
        assert max(v.amount for v in rep.violations) == pytest.approx(hand, abs=0.03)


# -- the gantry -------------------------------------------------------------------------------

def _tower_then_line(top: float) -> Toolpath:
    pts: list[tuple[float, float, float]] = []
    kinds: list[int] = []
    layers: list[int] = []
    zs = np.arange(0.2, top + 1e-9, 0.2)
    for k, z in enumerate(zs):  # a thin tower at (60, 60)
        pts += [(60.0, 60.0, float(z)), (62.0, 60.0, float(z))]
        if k:
            kinds.append(MoveKind.TRAVEL)
            layers.append(k)
        kinds.append(MoveKind.WALL_OUTER)
        layers.append(k)
    pts += [(150.0, 150.0, 0.2), (170.0, 150.0, 0.2)]  # then a first layer far away
    kinds += [MoveKind.TRAVEL, MoveKind.WALL_OUTER]
    layers += [len(zs), len(zs)]
    return make_toolpath(pts, kinds, layers)


def test_gantry_limit(marlin: Profile) -> None:
    rep = check_toolpath(_tower_then_line(30.0), marlin, Planar())
    v = worst(rep, "gantry")
    assert v.amount == pytest.approx(30.0 - 0.2 - 25.0, abs=1e-6)
    assert v.x >= 150 - 1e-9 and v.unit == "mm"
    assert check_toolpath(_tower_then_line(24.0), marlin, Planar()).ok


# -- a travel that would cross a ridge -------------------------------------------------------

def _ridge_then_travel(travel_z: float) -> Toolpath:
    pts: list[tuple[float, float, float]] = []
    kinds: list[int] = []
    layers: list[int] = []
    for k in range(10):  # a ridge along y at x = 110, 2 mm tall
        z = 0.2 * (k + 1)
        pts += [(110.0, 100.0, z), (110.0, 120.0, z)]
        if k:
            kinds.append(MoveKind.TRAVEL)
            layers.append(k)
        kinds.append(MoveKind.WALL_OUTER)
        layers.append(k)
    # travel to the start (x = 100) and across the ridge to x = 120 at travel_z
    pts += [(100.0, 110.0, travel_z), (120.0, 110.0, travel_z)]
    kinds += [MoveKind.TRAVEL, MoveKind.TRAVEL]
    layers += [10, 10]
    return make_toolpath(pts, kinds, layers)


def test_travel_across_ridge_collides(marlin: Profile) -> None:
    tp = _ridge_then_travel(0.6)
    rep = check_toolpath(tp, marlin, Planar())
    crossing = tp.n_moves - 1
    hits = [v for v in rep.violations if v.move == crossing]
    assert hits, rep.lines()
    v = max(hits, key=lambda h: h.amount)
    assert v.what == "nozzle cone"
    # 1.4 mm of ridge above the tip; the cone is 0.48 mm up at the exempt radius
    assert v.amount == pytest.approx(2.0 - 0.6 - 0.48, abs=0.06)
    assert abs(v.x - 110.0) < 2.0 and v.y == pytest.approx(110.0)


def test_lifted_travel_clears_ridge(marlin: Profile) -> None:
    assert check_toolpath(_ridge_then_travel(2.6), marlin, Planar()).ok


def test_planar_layers_pass_exactly(marlin: Profile) -> None:
    s = Planar()
    rep = check_toolpath(raster(s, n_layers=4), marlin, s, force_exact=True)
    assert rep.ok, rep.lines()


def test_order_within_layer_matters(marlin: Profile) -> None:
    """Printed uphill-first the layer's own material collides; previous layers (0.2 mm lower)
    alone do not, on a slope just past the limit: the check follows print order."""
    s = tilt(27.2)
    one = raster(s, n_layers=1)
    assert not check_toolpath(one, marlin, s).ok
    # the same single layer printed from low x to high x: nothing uphill is laid yet
    flipped = Toolpath(one.points[::-1].copy(), one.kind[::-1].copy(), one.layer.copy(),
                       one.e[::-1].copy(), one.feed.copy())
    assert check_toolpath(flipped, marlin, s).ok


# -- the report -----------------------------------------------------------------------------

def test_runs_merge_into_records(marlin: Profile) -> None:
    tp = raster(Planar(), n_layers=2)
    moves = np.array([3, 4, 5, 9, 10, tp.n_moves - 1])
    amounts = np.array([0.1, 0.3, 0.2, 0.5, 0.4, 0.7])
    where = np.column_stack([moves * 1.0, moves * 2.0, moves * 0.0])
    recs = merge_runs(moves, amounts, where, tp, "nozzle hex", "mm")
    assert [(r.move, r.count) for r in recs] == [(3, 3), (9, 2), (tp.n_moves - 1, 1)]
    assert recs[0].amount == pytest.approx(0.3) and recs[0].x == pytest.approx(4.0)
    assert recs[2].layer == 1


def test_report_json(marlin: Profile) -> None:
    s = tilt(35)
    rep = check_toolpath(raster(s, n_layers=2), marlin, s)
    data = rep.to_json()
    assert data["ok"] is False and data["summary"]["violations"] == len(data["violations"])
    rec = data["violations"][0]
    assert set(rec) >= {"layer", "x", "y", "z", "what", "amount", "unit", "move", "count"}
    lines = rep.lines()
    assert lines[0].startswith("heater block:") and "worst" in lines[0]
    assert any("collides by" in line for line in lines)
    assert len(rep.violations) < 40  # merged, readable


def test_degenerate_toolpaths(marlin: Profile) -> None:
    one = Toolpath(np.array([[110.0, 110.0, 5.0]]), np.zeros(0, dtype=np.int8),
                   np.zeros(0, dtype=np.int32), np.zeros(0), np.zeros(0))
    rep = check_toolpath(one, marlin, Planar())
    assert rep.ok and rep.summary["moves"] == 0
    travel_only = make_toolpath([(10.0, 10.0, 5.0), (200.0, 200.0, 5.0)], [MoveKind.TRAVEL],
                                [0])
    assert check_toolpath(travel_only, marlin, tilt(40)).ok  # nothing printed, nothing to hit
