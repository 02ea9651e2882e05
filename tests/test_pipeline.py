"""The slicing pipeline end to end on generated parts: the "Done when" properties of issue 3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from slicing_parts import box_with_holes, export, paper_block

from camber.host.profiles import load
from camber.slicer.pipeline import SliceResult, SliceSettings, slice_model
from camber.slicer.toolpath import MoveKind

PROFILE = load("marlin-generic")


@pytest.fixture(scope="module")
def parts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("parts")
    return {
        "box": export(trimesh.creation.box((20.0, 16.0, 6.0)), d, "box"),
        "cylinder": export(trimesh.creation.cylinder(radius=8.0, height=6.0, sections=96), d,
                           "cylinder"),
        "sphere": export(trimesh.creation.icosphere(subdivisions=4, radius=8.0), d, "sphere"),
        "holes": export(box_with_holes(), d, "holes"),
        "block": export(paper_block(), d, "block"),
        "small_block": export(paper_block(top=5.0, lx=12.0, ly=10.0), d, "small_block"),
    }


_cache: dict[tuple[str, str, float, float], SliceResult] = {}


def sliced(parts: dict[str, Path], name: str, surface: str, infill: float = 0.2,
           h: float = 0.2) -> SliceResult:
    key = (name, surface, infill, h)
    if key not in _cache:
        _cache[key] = slice_model(parts[name], PROFILE,
                                  SliceSettings(surface=surface, infill=infill, layer_height=h))
    return _cache[key]


CASES = [
    ("box", "planar"),
    ("block", "quadratic:A=-0.02,B=0"),
    ("sphere", "quadratic:A=-0.01,B=-0.01"),
    ("holes", "quadratic:A=0.01,B=-0.01"),
]


def _extrusion_ends(r: SliceResult) -> tuple[np.ndarray, np.ndarray]:
    tp = r.toolpath
    ext = np.flatnonzero(tp.extruding)
    pts = np.concatenate([tp.points[ext], tp.points[ext + 1]])
    layer = np.concatenate([tp.layer[ext], tp.layer[ext]])
    return pts, layer


@pytest.mark.parametrize(("name", "surface"), CASES)
def test_every_extrusion_point_lies_on_its_layer_surface(parts: dict[str, Path], name: str,
                                                         surface: str) -> None:
    r = sliced(parts, name, surface)
    pts, layer = _extrusion_ends(r)
    assert len(pts) > 100
    want = r.surface.height(pts[:, 0], pts[:, 1]) + r.toolpath.layer_offsets[layer]
    assert np.abs(pts[:, 2] - want).max() < 1e-6
    # and the layer offsets are the layers' c_k, stepping by h
    assert np.allclose(np.diff(r.toolpath.layer_offsets), 0.2)


@pytest.mark.parametrize(("name", "surface"), CASES)
def test_every_extrusion_point_lies_inside_the_part(parts: dict[str, Path], name: str,
                                                    surface: str) -> None:
    r = sliced(parts, name, surface)
    pts, _ = _extrusion_ends(r)
    rng = np.random.default_rng(0)
    sample = pts[rng.choice(len(pts), size=min(1500, len(pts)), replace=False)]
    depth = trimesh.proximity.signed_distance(r.placed.mesh, sample)  # > 0 inside
    w = r.stats["line_width"]
    assert depth.min() > -w / 2, f"a point lies {-depth.min():.3f} mm outside the part"


def _printed_top(r: SliceResult, upto: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """For each sample (xy (M, 2), taken during move upto[i]): the highest offset c_k of
    material printed before that move within half a line width; -inf where there is none."""
    tp = r.toolpath
    ext = np.flatnonzero(tp.extruding & (tp.e > 0))
    a, b = tp.points[ext, :2], tp.points[ext + 1, :2]
    n = np.maximum(np.ceil(np.hypot(*(b - a).T) / 0.1), 1).astype(int)
    src = np.repeat(np.arange(len(ext)), n + 1)
    t = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    dense = a[src] + t[:, None] * (b - a)[src]
    move = ext[src]
    c = tp.layer_offsets[tp.layer[move]]
    tree = cKDTree(dense)
    hits = tree.query_ball_point(xy, r.stats["line_width"] / 2 - 0.01)
    top = np.full(len(xy), -np.inf)
    for i, h in enumerate(hits):
        if h:
            h = np.asarray(h)
            before = h[move[h] < upto[i]]
            if len(before):
                top[i] = c[before].max()
    return top


@pytest.mark.parametrize(("name", "surface"), [("small_block", "quadratic:A=-0.02,B=0"),
                                                ("holes", "quadratic:A=0.01,B=-0.01"),
                                                ("cylinder", "planar")])
def test_no_travel_passes_below_printed_material(parts: dict[str, Path], name: str,
                                                  surface: str) -> None:
    r = sliced(parts, name, surface, h=0.3)
    tp = r.toolpath
    trav = np.flatnonzero(tp.kind == MoveKind.TRAVEL)
    a, b = tp.points[trav], tp.points[trav + 1]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / 0.2), 1).astype(int)
    src = np.repeat(np.arange(len(trav)), n + 1)
    t = np.concatenate([np.linspace(0, 1, k + 1) for k in n])
    samples = a[src] + t[:, None] * (b - a)[src]
    top = _printed_top(r, trav[src], samples[:, :2])
    covered = np.isfinite(top)
    assert covered.sum() > 1000  # the test does look at travels over printed material
    material = r.surface.height(samples[:, 0], samples[:, 1]) + top
    below = material[covered] - samples[covered, 2]
    assert below.max() <= 0.011, f"a travel dips {below.max():.3f} mm into printed material"
    # long travels rise at least z-hop over the material they cross
    lifted = (tp.kind[trav[src]] == MoveKind.TRAVEL) & (samples[:, 2] > material + 0.5)
    assert lifted.any()


@pytest.mark.parametrize(("name", "surface"), [
    ("box", "planar"), ("box", "quadratic:A=-0.01,B=0.01"),
    ("cylinder", "planar"), ("cylinder", "quadratic:A=-0.01,B=-0.01"),
    ("sphere", "planar"), ("sphere", "quadratic:A=-0.01,B=-0.01"),
    ("holes", "planar"), ("holes", "quadratic:A=0.01,B=-0.01"),
    ("block", "planar"), ("block", "quadratic:A=-0.02,B=0"),
])
def test_full_infill_volume_equals_part_volume(parts: dict[str, Path], name: str,
                                               surface: str) -> None:
    r = sliced(parts, name, surface, infill=1.0)
    ratio = r.stats["filament_mm3"] / r.placed.volume
    assert abs(ratio - 1.0) < 0.03, f"extruded {ratio:.4f} x the part volume"


def test_paper_block_layers_parallel_the_top_without_stair_steps(parts: dict[str, Path]) -> None:
    r = sliced(parts, "block", "quadratic:A=-0.02,B=0")
    tp = r.toolpath
    assert r.report.ok, r.report.lines()
    pts, layer = _extrusion_ends(r)
    # every layer prints something (no empty layer left at the top)
    assert np.array_equal(np.unique(tp.layer[tp.extruding]), np.arange(len(tp.layer_offsets)))
    # every layer is an offset copy of the top: z - S is one value per layer
    off = pts[:, 2] - r.surface.height(pts[:, 0], pts[:, 1])
    for k in np.unique(layer):
        sel = off[layer == k]
        assert np.ptp(sel) < 1e-6
    # the top layer follows the top z = 15 - 0.02 x^2 (x from the block's centre)
    top_k = int(layer.max())
    sel = layer == top_k
    x = pts[sel, 0] - r.placed.centre_xy[0]
    true_top = 15.0 - 0.02 * x**2
    dev = pts[sel, 2] - true_top
    assert np.abs(dev).max() <= 0.1 + 1e-6  # within half a layer: no stair steps
    # and it spans the whole block: from wall to wall in x
    assert x.min() < -9.5 and x.max() > 9.5
    # stair steps: how far the true top stands above the highest printed point, in thin x bins
    def staircase(res: SliceResult) -> float:
        t = res.toolpath
        ext = np.flatnonzero(t.extruding)
        a, b = t.points[ext], t.points[ext + 1]
        n = np.maximum(np.ceil(np.hypot(*(b - a)[:, :2].T) / 0.05), 1).astype(int)
        src = np.repeat(np.arange(len(ext)), n)
        f = (np.arange(len(src)) - np.repeat(np.cumsum(n) - n, n)) / n[src]
        p = a[src] + f[:, None] * (b - a)[src]
        xs = p[:, 0] - res.placed.centre_xy[0]
        inner = np.abs(xs) < 9.0  # away from the walls
        xs, zs = xs[inner], p[inner, 2]
        bins = np.floor(xs / 0.1).astype(int)
        order = np.lexsort((zs, bins))
        last = np.r_[bins[order][1:] != bins[order][:-1], True]
        top_z = zs[order][last]
        top_x = (bins[order][last] + 0.5) * 0.1
        gap = 15.0 - 0.02 * top_x**2 - top_z
        return float(np.ptp(gap))  # how much the gap under the true top varies: the steps

    curved_steps = staircase(r)
    flat_steps = staircase(sliced(parts, "block", "planar"))
    assert curved_steps < 0.03  # the top layer parallels the top: a constant gap
    assert flat_steps > 0.15  # planar layers leave steps of about a layer height
    # the surface's slope tells the max slope in stats
    assert 20.0 < r.stats["max_slope_deg"] < 23.0
    assert tp.layer_offsets[top_k] + 0.0 == pytest.approx(15.0, abs=0.2)


def test_skins_make_the_top_layers_solid(parts: dict[str, Path]) -> None:
    r = sliced(parts, "block", "quadratic:A=-0.02,B=0")
    tp = r.toolpath
    top = int(tp.layer.max())
    for k in range(top - 3, top + 1):
        kinds = set(np.unique(tp.kind[tp.layer == k]).tolist())
        assert MoveKind.SKIN in kinds and MoveKind.FILL not in kinds, k
    mid = top // 2
    assert MoveKind.FILL in set(np.unique(tp.kind[tp.layer == mid]).tolist())
    assert MoveKind.SKIN in set(np.unique(tp.kind[tp.layer == 0]).tolist())


def test_flat_stretches_stay_long_and_curves_get_dense(parts: dict[str, Path]) -> None:
    r = sliced(parts, "block", "quadratic:A=-0.02,B=0")
    tp = r.toolpath
    walls = np.flatnonzero(tp.kind == MoveKind.WALL_OUTER)
    d = tp.points[walls + 1] - tp.points[walls]
    along_y = np.abs(d[:, 0]) < 1e-9
    assert np.hypot(d[along_y, 0], d[along_y, 1]).max() > 20.0  # the straight y walls: one move
    along_x = np.abs(d[:, 1]) < 1e-9
    lx = np.abs(d[along_x, 0])
    assert lx.max() < 2.0  # curved in x: subdivided (sag 0.04 l^2 / 8 <= 0.01 -> l <= 1.42)
    sag = 0.04 * lx**2 / 8.0
    assert sag.max() <= 0.01 + 1e-9


def test_planar_layers_keep_moves_long(parts: dict[str, Path]) -> None:
    r = sliced(parts, "box", "planar")
    tp = r.toolpath
    walls = np.flatnonzero(tp.kind == MoveKind.WALL_OUTER)
    assert len(walls) <= 4 * 30 * 2  # 4 edges per loop, 30 layers: no needless subdivision


def test_bad_settings_are_refused(parts: dict[str, Path]) -> None:
    from camber.slicer.errors import SlicerInputError

    with pytest.raises(SlicerInputError, match="infill"):
        slice_model(parts["box"], PROFILE, SliceSettings(infill=1.5))
    with pytest.raises(SlicerInputError, match="layer height"):
        slice_model(parts["box"], PROFILE, SliceSettings(layer_height=0.0))
    with pytest.raises(SlicerInputError, match="surface"):
        slice_model(parts["box"], PROFILE, SliceSettings(surface="wavy"))


def test_ellipse_bead_model_extrudes_pi_over_4_of_volumetric(parts: dict[str, Path]) -> None:
    vol = sliced(parts, "box", "planar", infill=1.0)
    ell = slice_model(parts["box"], PROFILE,
                      SliceSettings(infill=1.0, bead_model="ellipse"))
    ratio = ell.stats["filament_mm3"] / vol.stats["filament_mm3"]
    assert ratio == pytest.approx(np.pi / 4, rel=0.01)


OPTIONAL = ["20mm-xyz-cube.stl", "torus.stl", "x-end-idler.stl",
            "SinCosFlatScaled_Positioned.stl", "wave_round.stl", "3DBenchy.stl"]


@pytest.mark.parametrize("model", OPTIONAL)
@pytest.mark.parametrize("surface", ["planar", "quadratic:A=-0.005,B=-0.005"])
def test_shared_models_full_infill_volume(shared_models: Path, model: str, surface: str) -> None:
    path = shared_models / model
    r = slice_model(path, PROFILE, SliceSettings(surface=surface, infill=1.0))
    ratio = r.stats["filament_mm3"] / r.placed.volume
    assert abs(ratio - 1.0) < 0.03, f"{model}: extruded {ratio:.4f} x the part volume"
