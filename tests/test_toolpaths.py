"""The 2-D stage: walls, skins, raster infill on synthetic shapely regions."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon

from camber.slicer.toolpath import MoveKind
from camber.slicer.toolpaths import (
    LayerPaths,
    PathSettings,
    _raster_segments_shapely,
    plan_layers,
    raster_segments,
    solid_masks,
)

W = 0.48


def _ring_with_hole() -> shapely.Polygon:
    return shapely.Point(0, 0).buffer(10, quad_segs=32).difference(shapely.box(-3, -2, 3, 2))


def _lengths(lp: LayerPaths, kind: MoveKind) -> float:
    d = np.diff(lp.xy, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1])[lp.kind == kind].sum())


@pytest.mark.parametrize("vertical", [False, True])
@pytest.mark.parametrize("spacing", [W, 2.4])
def test_raster_fills_the_area_and_stays_inside(vertical: bool, spacing: float) -> None:
    area = _ring_with_hole()
    seg = raster_segments(area, spacing, vertical)
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T).sum()
    # lines of spacing s over an area A have a total length close to A / s
    assert length * spacing == pytest.approx(area.area, rel=0.02)
    lines = shapely.linestrings(seg)
    assert shapely.covered_by(lines, area.buffer(1e-6)).all()
    # every line is straight along one axis
    axis = 0 if vertical else 1
    assert np.allclose(seg[:, 0, axis], seg[:, 1, axis])
    # agrees with shapely's own clipping
    ref = _raster_segments_shapely(area, np.unique(seg[:, 0, axis]), vertical)
    assert len(ref) == len(seg)
    assert np.allclose(np.sort(np.hypot(*(ref[:, 1] - ref[:, 0]).T)),
                       np.sort(np.hypot(*(seg[:, 1] - seg[:, 0]).T)))


def test_raster_is_boustrophedon_and_on_a_global_grid() -> None:
    seg = raster_segments(shapely.box(0.3, 0.1, 10.3, 5.1), 1.0, vertical=False)
    y = seg[:, 0, 1]
    assert np.allclose(y, np.arange(0.5, 5.0, 1.0))  # (i + 1/2) spacing, whatever the bbox
    dx = seg[:, 1, 0] - seg[:, 0, 0]
    assert np.all(np.sign(dx[0::2]) == 1) and np.all(np.sign(dx[1::2]) == -1)
    # consecutive lines start where the last one ended: short connectors
    gap = np.hypot(*(seg[1:, 0] - seg[:-1, 1]).T)
    assert gap.max() == pytest.approx(1.0)


def test_walls_are_inward_offsets_with_the_outer_wall_last() -> None:
    region = MultiPolygon([_ring_with_hole()])
    lp = plan_layers([region] * 3, PathSettings(W, perimeters=2, infill=0.2, top_layers=1,
                                                bottom_layers=1))[1]
    outer = lp.xy[1:][lp.kind == MoveKind.WALL_OUTER]
    inner = lp.xy[1:][lp.kind == MoveKind.WALL_INNER]
    d_out = shapely.distance(shapely.points(outer), region.boundary)
    d_in = shapely.distance(shapely.points(inner), region.boundary)
    # on the offset line, or farther in at the mitred corners around the hole
    assert d_out.min() == pytest.approx(W / 2, abs=1e-3)
    assert np.median(d_out) == pytest.approx(W / 2, abs=1e-3) and d_out.max() < W
    assert d_in.min() == pytest.approx(1.5 * W, abs=1e-3)
    assert np.median(d_in) == pytest.approx(1.5 * W, abs=1e-3) and d_in.max() < 2.5 * W
    first_outer = np.argmax(lp.kind == MoveKind.WALL_OUTER)
    last_inner = len(lp.kind) - 1 - np.argmax(lp.kind[::-1] == MoveKind.WALL_INNER)
    assert last_inner < first_outer  # inner walls first, then the outer wall
    # both the outside and the hole get walls: 2 rings per depth
    travel_between_walls = (lp.kind[:first_outer] == MoveKind.TRAVEL).sum()
    assert travel_between_walls >= 2


def test_infill_alternates_0_and_90_degrees() -> None:
    region = MultiPolygon([shapely.box(0, 0, 20, 20)])
    layers = plan_layers([region] * 6, PathSettings(W, perimeters=1, infill=0.2, top_layers=1,
                                                    bottom_layers=1))
    for lp in layers[1:5]:
        sel = lp.kind == MoveKind.FILL
        d = np.diff(lp.xy, axis=0)[sel]
        if lp.k % 2 == 0:
            assert np.allclose(d[:, 1], 0)  # along x
        else:
            assert np.allclose(d[:, 0], 0)  # along y
        # sparse: spacing w / density
        assert _lengths(lp, MoveKind.FILL) * W / 0.2 == pytest.approx((20 - 2 * W) ** 2,
                                                                       rel=0.05)


def test_skins_where_the_part_ends_above_or_below() -> None:
    big = MultiPolygon([shapely.box(0, 0, 20, 20)])
    small = MultiPolygon([shapely.box(5, 5, 15, 15)])
    regions = [big] * 8 + [small] * 8
    solid = solid_masks(regions, top_layers=3, bottom_layers=2)
    assert solid[0].area == pytest.approx(400) and solid[1].area == pytest.approx(400)
    assert solid[2].area == pytest.approx(0)
    # the big layers under the step are solid outside the small square (the part ends there)
    for k in (5, 6, 7):
        assert solid[k].area == pytest.approx(300)
    assert solid[4].area == pytest.approx(0)
    # the small layers: solid at their top, and not over the big ones below
    assert solid[8].area == pytest.approx(0) and solid[12].area == pytest.approx(0)
    for k in (13, 14, 15):
        assert solid[k].area == pytest.approx(100)
    layers = plan_layers(regions, PathSettings(W, perimeters=1, infill=0.2, top_layers=3,
                                               bottom_layers=2))
    assert (layers[6].kind == MoveKind.SKIN).any() and (layers[6].kind == MoveKind.FILL).any()
    assert not (layers[15].kind == MoveKind.FILL).any()


def test_full_infill_area_coverage() -> None:
    region = MultiPolygon([_ring_with_hole(), shapely.box(15, 15, 25, 18)])
    lp = plan_layers([region] * 9, PathSettings(W, perimeters=2, infill=1.0))[4]
    covered = sum(_lengths(lp, k) for k in (MoveKind.WALL_OUTER, MoveKind.WALL_INNER,
                                             MoveKind.FILL, MoveKind.SKIN)) * W
    assert covered == pytest.approx(region.area, rel=0.02)


def test_empty_and_tiny_regions_give_empty_layers() -> None:
    layers = plan_layers([MultiPolygon(), MultiPolygon([shapely.box(0, 0, 0.3, 0.3)])],
                         PathSettings(W))
    assert all(lp.empty for lp in layers)
    assert plan_layers([], PathSettings(W)) == []


def test_each_island_is_printed_whole_before_the_next() -> None:
    a = shapely.box(0, 0, 10, 10)
    b = shapely.box(30, 0, 40, 10)
    c = shapely.box(60, 0, 70, 10)
    region = MultiPolygon([a, c, b])  # b is nearer to a than c is
    lp = plan_layers([region] * 12, PathSettings(W, perimeters=2, infill=0.2))[5]
    printing = lp.kind != MoveKind.TRAVEL
    x = lp.xy[1:][printing, 0]
    island = np.digitize(x, [20, 50])  # 0: a, 1: b, 2: c
    assert (np.diff(island) >= 0).all()  # a, then b, then c, never back
    assert set(island.tolist()) == {0, 1, 2}
    kinds = lp.kind[printing]
    for i in range(3):
        k = kinds[island == i]
        # per island: inner wall, outer wall, then infill
        first = {kind: np.argmax(k == kind) for kind in (MoveKind.WALL_INNER, MoveKind.WALL_OUTER,
                                                         MoveKind.FILL)}
        assert first[MoveKind.WALL_INNER] < first[MoveKind.WALL_OUTER] < first[MoveKind.FILL]
