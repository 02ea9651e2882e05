"""Regions from section loops: even-odd nesting, orientation, repair of bad loops."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import MultiPolygon, Point, Polygon, box

from camber.slicer.intersect import Rings
from camber.slicer.regions import build_regions


def square(cx: float, cy: float, half: float, ccw: bool = True) -> np.ndarray:
    """(4, 3) corners of a square (z = 0), counter-clockwise unless told."""
    pts = np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                    [cx - half, cy + half]], dtype=float)
    if not ccw:
        pts = pts[::-1]
    return np.hstack([pts, np.zeros((4, 1))])


def rings_of(loops: list[tuple[int, np.ndarray]], closed: list[bool] | None = None) -> Rings:
    """Rings from (plane, (n, 3) points) pairs."""
    points = np.concatenate([p for _, p in loops]) if loops else np.zeros((0, 3))
    starts = np.concatenate([[0], np.cumsum([len(p) for _, p in loops])]).astype(np.int64)
    plane = np.array([k for k, _ in loops], dtype=np.int64)
    flags = np.array(closed if closed is not None else [True] * len(loops), dtype=bool)
    return Rings(points, starts, plane, flags)


def test_nested_loops_alternate_between_material_and_hole() -> None:
    # depth 0 shell, depth 1 hole, depth 2 island in the hole, depth 3 hole in the island,
    # wound every which way: nesting, not winding, decides
    loops = [(0, square(0, 0, 10, ccw=False)), (0, square(0, 0, 7)), (0, square(0, 0, 4)),
             (0, square(0, 0, 1, ccw=False))]
    (region,) = build_regions(rings_of(loops), 1)
    assert isinstance(region, MultiPolygon)
    assert region.area == (400 - 196) + (64 - 4)
    polys = sorted(region.geoms, key=lambda p: -p.area)
    assert len(polys) == 2 and all(len(p.interiors) == 1 for p in polys)
    assert polys[0].exterior.is_ccw and not polys[0].interiors[0].is_ccw
    inside = [(8.5, 0), (2.5, 0), (0, -9)]
    outside = [(5.5, 0), (0, 0), (0, 5), (11, 0)]
    assert all(region.contains(Point(p)) for p in inside)
    assert not any(region.intersects(Point(p)) for p in outside)


def test_islands_and_several_holes_per_layer_and_empty_layers() -> None:
    loops = [(1, square(0, 0, 10)), (1, square(-5, 0, 2)), (1, square(5, 0, 2)),
             (1, square(40, 0, 3)), (3, square(0, 0, 1))]
    regions = build_regions(rings_of(loops), 4)
    assert [r.is_empty for r in regions] == [True, False, True, False]
    assert regions[1].area == 400 - 16 - 16 + 36
    shells = sorted(regions[1].geoms, key=lambda p: -p.area)
    assert [len(p.interiors) for p in shells] == [2, 0]
    assert regions[3].area == 4


def test_open_and_tiny_loops_are_ignored() -> None:
    sliver = np.array([[0, 0, 0], [1e-4, 0, 0], [0, 1e-4, 0]], dtype=float)
    loops = [(0, square(0, 0, 5)), (0, square(20, 0, 5)), (0, sliver)]
    (region,) = build_regions(rings_of(loops, closed=[True, False, True]), 1)
    assert region.area == 100


def test_self_touching_loop_is_repaired() -> None:
    # a figure of eight (two squares sharing a corner, traced as one loop)
    eight = np.array([[0, 0], [2, 0], [2, 2], [4, 2], [4, 4], [2, 4], [2, 2], [0, 2]], float)
    loops = [(0, np.hstack([eight, np.zeros((8, 1))]))]
    (region,) = build_regions(rings_of(loops), 1)
    assert region.is_valid
    assert abs(region.area - 8.0) < 1e-12


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=1, max_size=12,
                unique=True),
       st.integers(1, 4))
def test_grid_of_nested_squares(cells: list[tuple[int, int]], depth: int) -> None:
    """Concentric squares in grid cells: the region is the even-odd union, as shapely's
    symmetric difference of all loops says."""
    loops = []
    expected = Polygon()
    for i, j in cells:
        for d in range(depth):
            sq = square(30 * i, 30 * j, 12 - 3 * d, ccw=bool((i + j + d) % 2))
            loops.append((0, sq))
            expected = expected.symmetric_difference(Polygon(sq[:, :2]))
    (region,) = build_regions(rings_of(loops), 1)
    assert region.is_valid
    assert abs(region.area - expected.area) < 1e-9
    assert region.symmetric_difference(expected).area < 1e-9
    assert region.within(box(-20, -20, 200, 200))


def test_touching_shells_are_merged() -> None:
    """Two solids sharing a face (a non-manifold mesh) give loops that touch: the region is
    their union, valid, not two polygons sharing an edge."""
    left = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], dtype=float)
    right = left + np.array([10.0, 0.0, 0.0])
    island = square(50, 50, 2)
    (region,) = build_regions(rings_of([(0, left), (0, right), (0, island)]), 1)
    assert region.is_valid
    assert len(region.geoms) == 2
    assert abs(region.area - 216.0) < 1e-9
