"""Lifting, flow, travel planning and the time estimate, on synthetic paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from camber.slicer.estimate import move_times
from camber.slicer.flow import extrusion, feed_rates, thickness
from camber.slicer.lift import lift, subdivision_counts
from camber.slicer.profile import Speeds
from camber.slicer.surfaces import Planar, Quadratic
from camber.slicer.toolpath import MoveKind
from camber.slicer.toolpaths import LayerPaths
from camber.slicer.travel import max_height_along, plan_travels

AREA_F = math.pi * (1.75 / 2) ** 2
F, T = np.int8(MoveKind.FILL), np.int8(MoveKind.TRAVEL)


def _layer(k: int, xy: list[list[float]], kinds: list[int]) -> LayerPaths:
    return LayerPaths(k, np.array(xy, dtype=float), np.array(kinds, dtype=np.int8))


def test_lifted_chords_sag_at_most_the_tolerance_and_flat_stays_long() -> None:
    s = Quadratic(-0.02, 0.0, 0.0, 0.0)
    lp = _layer(0, [[-10, 0], [10, 0], [10, 20]], [F, F])
    out = lift([lp], np.array([5.0]), s, tol=0.01)
    pts = out.points
    assert np.allclose(pts[:, 2], s.height(pts[:, 0], pts[:, 1]) + 5.0)
    along_x = np.abs(np.diff(pts[:, 1])) < 1e-12
    lx = np.abs(np.diff(pts[:, 0]))[along_x]
    assert (0.04 * lx**2 / 8).max() <= 0.01 + 1e-12
    assert 14 <= along_x.sum() <= 16  # ceil(20 / sqrt(8 * 0.01 / 0.04)) = 15 pieces
    assert (~along_x).sum() == 1  # the straight y run (S constant along it) is one move
    n = subdivision_counts(Planar(), np.zeros((1, 2)), np.array([[100.0, 0.0]]), 0.01)
    assert n.tolist() == [1]


def test_long_travels_are_marked_and_not_subdivided() -> None:
    s = Quadratic(-0.02, -0.02, 0.0, 0.0)
    l0 = _layer(0, [[0, 0], [1, 0], [2, 0], [9, 0], [10, 0]], [F, T, T, F])
    l1 = _layer(1, [[0, 1], [5, 1]], [F])
    out = lift([l0, l1], np.array([0.2, 0.4]), s, tol=0.01, comb_max=3.0)
    long = out.kind[out.long_travel]
    assert (long == MoveKind.TRAVEL).all()
    assert out.long_travel.sum() == 2  # the 7 mm jump and the move up to layer 1
    # the 1 mm travel within layer 0 follows the surface (kept short)
    short = (out.kind == MoveKind.TRAVEL) & ~out.long_travel
    assert short.sum() >= 1
    assert out.layer[-1] == 1 and out.layer[0] == 0


def test_volumetric_flow_uses_xy_length_and_vertical_thickness() -> None:
    pts = np.array([[0.0, 0, 1.0], [10.0, 0, 1.0], [10.0, 0, 1.0], [20.0, 0, 6.0]])
    kind = np.array([F, F, F], dtype=np.int8)
    layer = np.array([3, 3, 3], dtype=np.int32)
    e = extrusion(pts, kind, layer, np.array([0.2, 0.4, 0.6, 1.0]), Planar(), line_width=0.48,
                  layer_height=0.2, filament_diameter=1.75, bed_z=0.0)
    assert e[0] == pytest.approx(0.48 * 0.2 * 10 / AREA_F)
    assert e[1] == 0.0  # zero length
    assert e[2] == pytest.approx(e[0])  # a sloped move: XY length, not 3-D length
    ell = extrusion(pts, kind, layer, np.array([0.2, 0.4, 0.6, 1.0]), Planar(), line_width=0.48,
                    layer_height=0.2, filament_diameter=1.75, bed_z=0.0, model="ellipse")
    assert ell[0] == pytest.approx(math.pi / 4 * e[0])  # the paper's Eq. 5 over 4
    assert ell[2] == pytest.approx(math.pi / 4 * e[0] * math.hypot(10, 5) / 10)


def test_thickness_tapers_where_the_lowest_layers_meet_the_bed() -> None:
    s = Quadratic(-0.02, 0.0, 0.0, 0.0)  # a dome: S = 0 at x = 0, -2 at |x| = 10
    h = 0.2
    offsets = h + h * np.arange(20)
    x = np.array([0.0, 3.0, 5.0, 7.0, 9.0])
    xy = np.column_stack([x, np.zeros_like(x)])
    k = 5
    t = thickness(s, xy, np.full(len(x), k, dtype=np.int32), offsets, h, 0.0)
    top = s.height(x, 0 * x) + offsets[k]
    below_printed = top - 1.5 * h >= 0
    assert np.allclose(t[below_printed], h)
    assert np.allclose(t[~below_printed], top[~below_printed])
    assert (~below_printed).any() and below_printed.any()
    # and thin slivers extrude nothing
    pts = np.array([[9.9, 0, s.height(9.9, 0) + 0.01], [10.0, 0, s.height(10.0, 0) + 0.01]])
    e = extrusion(pts, np.array([F], dtype=np.int8), np.array([0], dtype=np.int32),
                  np.array([0.01 + 0.0]), s, line_width=0.48, layer_height=h,
                  filament_diameter=1.75, bed_z=0.0)
    assert e[0] == 0.0


def test_travel_lifts_over_the_highest_printed_point_and_retracts() -> None:
    s = Quadratic(-0.05, 0.0, 0.0, 0.0)  # a ridge along y at x = 0
    l0 = _layer(0, [[-10, 0], [-9, 0], [9, 0], [10, 0]], [F, T, F])
    offsets = np.array([6.0])
    out = lift([l0], offsets, s, tol=0.01, comb_max=3.0)
    e = np.zeros(len(out.kind))
    plan = plan_travels(out, e, s, z_hop=0.6, retract_length=0.8, z_max=250.0)
    kinds = plan.kind.tolist()
    r = kinds.index(MoveKind.RETRACT)
    assert kinds[r : r + 5] == [MoveKind.RETRACT, MoveKind.TRAVEL, MoveKind.TRAVEL,
                                MoveKind.TRAVEL, MoveKind.UNRETRACT]
    assert plan.e[r] == -0.8 and plan.e[r + 4] == 0.8
    cross = plan.points[r + 2]
    # the ridge's top (S = 0 at x = 0) + z-hop, plus at most the sampling bound
    assert 6.6 <= cross[2] <= 6.6 + 0.005
    assert plan.vertical[r + 1] and plan.vertical[r + 3] and not plan.vertical[r + 2]
    # the approach comes from above the first point
    assert plan.points[0, 2] > plan.points[1, 2] and plan.kind[0] == MoveKind.TRAVEL
    capped = plan_travels(out, e, s, z_hop=0.6, retract_length=0.0, z_max=6.1)
    assert capped.points[:, 2].max() <= 6.1 + 1e-9
    assert MoveKind.RETRACT not in capped.kind.tolist()


def test_max_height_along_bounds_the_surface() -> None:
    s = Quadratic(-0.05, -0.01, 1.0, 2.0)
    rng = np.random.default_rng(3)
    a = rng.uniform(-20, 20, (200, 2))
    b = rng.uniform(-20, 20, (200, 2))
    bound = max_height_along(s, a, b)
    t = np.linspace(0, 1, 1001)
    dense = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    true = s.height(dense[..., 0], dense[..., 1]).max(axis=1)
    assert np.all(bound >= true - 1e-12)
    assert np.all(bound - true < 0.05)


def test_feed_rates_by_kind_and_first_layer() -> None:
    kind = np.array([MoveKind.WALL_OUTER, MoveKind.FILL, MoveKind.TRAVEL, MoveKind.RETRACT,
                     MoveKind.FILL], dtype=np.int8)
    layer = np.array([1, 1, 1, 1, 0], dtype=np.int32)
    f = feed_rates(kind, layer, Speeds(), 35.0, np.array([0, 0, 1, 0, 0], dtype=bool))
    assert f.tolist() == [30.0, 50.0, 10.0, 35.0, 20.0]
    # on a curved layer, extrusions that lie on the bed get the first layer's speed too
    bed = np.array([1, 0, 1, 1, 0], dtype=bool)
    f = feed_rates(kind, layer, Speeds(), 35.0, None, bed)
    assert f.tolist() == [20.0, 50.0, 120.0, 35.0, 20.0]


def test_trapezoidal_times() -> None:
    # one 100 mm move at 50 mm/s, a = 1000: accelerate 1.25 mm, cruise, decelerate
    pts = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    t = move_times(pts, np.array([50.0]), np.array([1.0]), np.array([1000.0]))
    assert t[0] == pytest.approx(100 / 50 + 50 / 1000)
    # too short to reach the feed: a triangle, 2 sqrt(L / a)
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    t = move_times(pts, np.array([100.0]), np.array([0.0]), np.array([1000.0]))
    assert t[0] == pytest.approx(2 * math.sqrt(1 / 1000))
    # a retraction: zero length, |E| / feed
    pts = np.array([[0.0, 0, 0], [0.0, 0, 0]])
    t = move_times(pts, np.array([35.0]), np.array([-0.7]), np.array([1000.0]))
    assert t[0] == pytest.approx(0.02)
    # going straight on is faster than turning a corner
    straight = np.array([[0.0, 0, 0], [10, 0, 0], [20, 0, 0]])
    corner = np.array([[0.0, 0, 0], [10, 0, 0], [10, 10, 0]])
    args = (np.array([50.0, 50.0]), np.zeros(2), np.array([1000.0, 1000.0]))
    assert move_times(straight, *args).sum() < move_times(corner, *args).sum()


def test_travels_inside_the_walls_comb_on_the_surface_and_others_lift() -> None:
    import shapely

    s = Quadratic(-0.01, 0.0, 0.0, 0.0)
    u = shapely.box(0, 0, 20, 4).union(shapely.box(0, 0, 4, 20))  # an L: (18, 2) -> (2, 18)
    inside = LayerPaths(0, np.array([[1.0, 1], [18, 2], [2, 3], [2, 18]]),
                        np.array([F, T, F], dtype=np.int8), comb=u)
    across = LayerPaths(1, np.array([[1.0, 1], [18, 2], [2, 18], [2, 19]]),
                        np.array([F, T, F], dtype=np.int8), comb=u)
    out = lift([inside, across], np.array([0.2, 0.4]), s, tol=0.01, comb_max=3.0)
    trav = out.kind == MoveKind.TRAVEL
    # layer 0: a 16 mm travel inside the L follows the surface, subdivided, not retracted
    assert not out.long_travel[trav & (out.layer == 0)].any()
    assert (trav & (out.layer == 0)).sum() > 1
    # layer 1: from (18, 2) straight to (2, 18) leaves the L: lifted; and the layer change too
    assert out.long_travel[trav & (out.layer == 1)].sum() == 2
    no_comb = lift([inside], np.array([0.2]), s, tol=0.01, comb_max=3.0, comb_inside=False)
    assert no_comb.long_travel.sum() == 1
