"""Layers: offsets, exact intersection points and section regions against analytic parts.

The reference regions are built independently of the slicer: for a prism (a part whose z-range
over its footprint is [0, H]) the region at offset c is footprint ∩ {0 <= S + c <= H}, with the
quadratic's level sets drawn as fine ellipses or strips by shapely.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import MultiPolygon, Point, Polygon, box

from camber.host.profiles import load as load_profile
from camber.slicer.errors import SlicerInputError
from camber.slicer.layers import (
    FLAT_TOL,
    Layer,
    layer_offsets,
    prepare,
    section_rings,
    slice_layers,
)
from camber.slicer.mesh import LoadedMesh, PlacedMesh, load_mesh, place
from camber.slicer.profile import Profile
from camber.slicer.surfaces import Planar, Quadratic, Surface
from camber.slicer.verticals import VerticalIndex, part_z_range

H = 0.2
PROFILE: Profile = load_profile("marlin-generic")
CX, CY = PROFILE.bed_center
BIG = box(-1000, -1000, 1000, 1000)


def placed_of(mesh: trimesh.Trimesh) -> PlacedMesh:
    return place(LoadedMesh(mesh, "generated"), PROFILE)


def ellipse(A: float, B: float, x0: float, y0: float, q: float) -> Polygon:
    """{|A| dx^2 + |B| dy^2 <= q} as a fine polygon (empty for q <= 0)."""
    if q <= 0:
        return Polygon()
    circle = Point(0, 0).buffer(1.0, quad_segs=1024)
    return affinity.translate(affinity.scale(circle, math.sqrt(q / abs(A)),
                                             math.sqrt(q / abs(B)), origin=(0, 0)), x0, y0)


def band(s: Quadratic, lo: float, hi: float) -> shapely.Geometry:
    """{lo <= S(x, y) <= hi} within BIG, for A, B of one sign, or B = 0."""
    A, B = s.A, s.B
    if B == 0.0:
        # strips in x: lo <= A dx^2 <= hi
        a, b = sorted((lo / A, hi / A))
        a = max(a, 0.0)
        if b < a:
            return Polygon()
        outer = box(s.x0 - math.sqrt(b), -1000, s.x0 + math.sqrt(b), 1000)
        inner = box(s.x0 - math.sqrt(a), -1000, s.x0 + math.sqrt(a), 1000)
        return outer.difference(inner) if a > 0 else outer
    assert A * B > 0
    if A > 0:
        below = ellipse(A, B, s.x0, s.y0, hi)  # S <= hi
        above = BIG.difference(ellipse(A, B, s.x0, s.y0, lo))  # S >= lo
    else:
        below = BIG.difference(ellipse(A, B, s.x0, s.y0, -hi))
        above = ellipse(A, B, s.x0, s.y0, -lo)
    return below.intersection(above)


def prism_region(footprint: shapely.Geometry, height: float, surface: Surface,
                 c: float) -> shapely.Geometry:
    """Section of a prism [0, height] over `footprint` by z = S + c."""
    if isinstance(surface, Planar):
        # half-open like the slicer: a plane exactly on the top still sees the part below it
        return footprint if 0 < c <= height else Polygon()
    assert isinstance(surface, Quadratic)
    return footprint.intersection(band(surface, -c, height - c))


def check_prism(mesh: trimesh.Trimesh, footprint_local: shapely.Geometry, height: float,
                surface: Surface, tol_area: float) -> list[Layer]:
    """Slice a prism and compare every layer with the reference region."""
    placed = placed_of(mesh)
    shift = (CX - (mesh.bounds[0, 0] + mesh.bounds[1, 0]) / 2,
             CY - (mesh.bounds[0, 1] + mesh.bounds[1, 1]) / 2)
    footprint = affinity.translate(footprint_local, *shift)
    layers = slice_layers(placed, surface, H)
    assert layers, "no layers"
    for layer in layers:
        assert isinstance(layer.region, MultiPolygon)
        assert layer.region.is_valid
        ref = prism_region(footprint, height, surface, layer.offset - H / 2)
        diff = layer.region.symmetric_difference(ref).area
        assert diff <= tol_area, (layer.k, layer.offset, layer.region.area, ref.area, diff)
    return layers


QUADRATICS = [
    Quadratic(-0.005, -0.005, CX, CY),  # dome (the benchmark's)
    Quadratic(-0.02, 0.0, CX, CY),  # the paper's cylinder
    Quadratic(0.004, 0.004, CX + 5, CY - 3),  # bowl, off centre
    Quadratic(-0.01, -0.003, CX - 4, CY + 2),  # elliptic
]


@pytest.mark.parametrize("surface", [Planar(), *QUADRATICS], ids=lambda s: s.spec())
def test_box_sections(surface: Surface) -> None:
    m = trimesh.creation.box((40, 30, 10))
    layers = check_prism(m, box(-20, -15, 20, 15), 10.0, surface, tol_area=0.25)
    if isinstance(surface, Planar):
        assert len(layers) == 50
        assert all(layer.region.area == pytest.approx(1200.0, rel=1e-12) for layer in layers)


@pytest.mark.parametrize("surface", [Planar(), QUADRATICS[0], QUADRATICS[1]],
                         ids=lambda s: s.spec())
def test_cylinder_sections(surface: Surface) -> None:
    m = trimesh.creation.cylinder(radius=12, height=15, sections=96)
    footprint = shapely.convex_hull(shapely.multipoints(m.vertices[:, :2]))
    check_prism(m, footprint, 15.0, surface, tol_area=0.25)


def _box_with_holes() -> tuple[trimesh.Trimesh, shapely.Geometry]:
    block = trimesh.creation.box((40, 30, 8))
    centres = [(-10.0, 0.0), (10.0, 4.0), (8.0, -8.0)]
    holes = [trimesh.creation.cylinder(3.0, 20.0, sections=48,
                                       transform=trimesh.transformations.translation_matrix(
                                           (x, y, 0.0))) for x, y in centres]
    part = trimesh.boolean.difference([block, *holes], engine="manifold")
    footprint = box(-20, -15, 20, 15)
    for h in holes:
        hull = shapely.convex_hull(shapely.multipoints(h.vertices[:, :2]))
        footprint = footprint.difference(hull)
    return part, footprint


@pytest.mark.parametrize("surface", [Planar(), QUADRATICS[0], QUADRATICS[1]],
                         ids=lambda s: s.spec())
def test_box_with_holes_sections(surface: Surface) -> None:
    part, footprint = _box_with_holes()
    assert part.is_watertight
    layers = check_prism(part, footprint, 8.0, surface, tol_area=0.25)
    if isinstance(surface, Planar):
        for layer in layers:
            (poly,) = layer.region.geoms
            assert len(poly.interiors) == 3


def _ball_region_area(R: float, centre_z: float, a: float, c: float) -> float:
    """Area of the section of the ball |p - (0, 0, centre_z)| <= R by z = c - a r^2 (dense
    radial integration; the surface is centred on the ball's axis)."""
    r = np.linspace(0.0, R, 100_001)
    half = np.sqrt(np.maximum(R * R - r * r, 0.0))
    z = c - a * r * r
    inside = (z >= centre_z - half) & (z <= centre_z + half)
    return float(np.trapezoid(2 * np.pi * r * inside, r))


@pytest.mark.parametrize("a", [0.0, 0.005, 0.03])
def test_sphere_sections(a: float) -> None:
    """The mesh lies between the ball through its vertices and the ball touching its facets,
    so its section does too (sections grow with the solid); 0.03 is nearly parallel to the
    sphere's top, where the section's edge is most sensitive."""
    R = 15.0
    m = trimesh.creation.icosphere(subdivisions=5, radius=R)
    placed = placed_of(m)
    centre = placed.mesh.centroid
    normals = placed.mesh.face_normals
    r_in = float(np.min(np.einsum("ij,ij->i", placed.vertices[placed.faces[:, 0]] - centre,
                                  normals)))
    assert R - 0.01 < r_in < R
    surface: Surface = Planar() if a == 0 else Quadratic(-a, -a, centre[0], centre[1])
    layers = slice_layers(placed, surface, H)
    tol = 1e-3  # the slicer's vertical tolerance
    for layer in layers:
        c = layer.offset - H / 2
        lo = _ball_region_area(r_in - tol, centre[2], a, c)
        hi = _ball_region_area(R + tol, centre[2], a, c)
        assert lo - 0.03 <= layer.region.area <= hi + 0.03, layer.k
    if a == 0:
        assert len(layers) == round(2 * R / H)


def test_torus_keeps_its_hole() -> None:
    m = trimesh.creation.torus(major_radius=12, minor_radius=4, major_sections=64,
                               minor_sections=32)
    for surface in (Planar(), Quadratic(-0.004, -0.004, CX, CY)):
        layers = slice_layers(placed_of(m), surface, H)
        middle = [layer for layer in layers if 8 <= layer.k < len(layers) - 8]
        assert middle
        for layer in middle:
            (poly,) = layer.region.geoms
            assert len(poly.interiors) == 1
            hole = Polygon(poly.interiors[0])
            assert hole.contains(Point(CX, CY))  # the torus's hole, not a sliver
            assert hole.area > math.pi * 6**2


@pytest.mark.parametrize("name", ["sphere", "torus", "holes", "rotated"])
def test_planar_agrees_with_trimesh_sections(name: str) -> None:
    if name == "sphere":
        m = trimesh.creation.icosphere(subdivisions=4, radius=10)
    elif name == "torus":
        m = trimesh.creation.torus(major_radius=10, minor_radius=3)
    elif name == "holes":
        m = _box_with_holes()[0]
    else:
        m = trimesh.creation.box((20, 10, 6))
        m.apply_transform(trimesh.transformations.euler_matrix(0.3, 0.5, 0.7))
    placed = placed_of(m)
    layers = slice_layers(placed, Planar(), H)
    heights = [layer.offset - H / 2 for layer in layers]
    sections = placed.mesh.section_multiplane(plane_origin=[0, 0, 0], plane_normal=[0, 0, 1],
                                              heights=heights)
    for layer, sec in zip(layers, sections, strict=True):
        expected = 0.0 if sec is None else sum(p.area for p in sec.polygons_full)
        assert layer.region.area == pytest.approx(expected, rel=1e-9, abs=1e-9), layer.k
        n_holes = sum(len(p.interiors) for p in layer.region.geoms)
        expected_holes = 0 if sec is None else sum(len(p.interiors) for p in sec.polygons_full)
        assert n_holes == expected_holes


def test_offsets_cover_the_part() -> None:
    m = trimesh.creation.box((40, 30, 10))
    placed = placed_of(m)
    for surface in (Planar(), *QUADRATICS):
        prepared = prepare(placed, surface)
        offsets = layer_offsets(prepared.sheared, H)
        # z - S over the whole part (its extremes may lie inside a facet): a dense grid over
        # the bottom (z = 0) and top (z = 10) faces
        gx, gy = np.meshgrid(np.linspace(CX - 20, CX + 20, 801), np.linspace(CY - 15, CY + 15, 601))
        s = surface.height(gx, gy)
        w_min, w_max = float((0.0 - s).min()), float((10.0 - s).max())
        assert abs(offsets[0] - (w_min + H)) < 1e-3
        assert np.allclose(np.diff(offsets), H)
        assert offsets[-1] >= w_max - 1e-3 and offsets[-1] - H < w_max
        layers = slice_layers(placed, surface, H)
        assert [layer.k for layer in layers] == list(range(len(offsets)))
        assert np.allclose([layer.offset for layer in layers], offsets)
    with pytest.raises(SlicerInputError):
        layer_offsets(np.array([0.0, 1.0]), 0.0)


@pytest.mark.parametrize("surface", [QUADRATICS[0], Quadratic(-0.02, 0.0, CX, CY),
                                     Quadratic(0.05, -0.03, CX + 3, CY)],
                         ids=lambda s: s.spec())
def test_points_lie_on_their_surface_and_on_the_part(surface: Quadratic) -> None:
    m = trimesh.creation.icosphere(subdivisions=3, radius=12)
    m.apply_translation((0, 0, 0))
    placed = placed_of(m)
    prepared = prepare(placed, surface)
    offsets = layer_offsets(prepared.sheared, H) - H / 2
    rings = section_rings(prepared, offsets)
    assert rings.count > 0 and rings.closed.all()
    pts = rings.points
    plane = np.repeat(rings.plane, np.diff(rings.starts))
    on_surface = pts[:, 2] - surface.height(pts[:, 0], pts[:, 1]) - offsets[plane]
    assert np.abs(on_surface).max() < 1e-6  # 1 micron is 1e-3 mm
    _, distance, _ = trimesh.proximity.closest_point(placed.mesh, pts)
    assert distance.max() < 1e-6


def test_closed_curve_inside_one_large_facet_is_found() -> None:
    """A dome whose level curve is a small circle inside one big top facet, touching none of
    its edges: without refining the facet it would be missed."""
    m = trimesh.creation.box((30, 30, 10))
    placed = placed_of(m)
    v, f = placed.vertices, placed.faces
    top = np.flatnonzero(np.all(v[f][:, :, 2] == 10.0, axis=1))[0]
    tri = v[f[top]][:, :2]
    edges = np.linalg.norm(np.roll(tri, -1, axis=0) - tri, axis=1)
    opposite = np.roll(edges, -1)  # side opposite each corner
    incentre = (opposite[:, None] * tri).sum(axis=0) / opposite.sum()
    inradius = Polygon(tri).area * 2 / edges.sum()
    a = 0.05
    surface = Quadratic(-a, -a, float(incentre[0]), float(incentre[1]))
    layers = slice_layers(placed, surface, H)
    found = 0
    for layer in layers:
        c = layer.offset - H / 2
        r2 = (c - 10.0) / a  # the circle S + c = 10 on the top facet
        if not 0 < r2 < (0.6 * inradius) ** 2:
            continue
        holes = [Polygon(ring) for p in layer.region.geoms for ring in p.interiors]
        inner = [hole for hole in holes if hole.distance(Point(incentre)) == 0]
        assert len(inner) == 1, layer.k
        assert inner[0].area == pytest.approx(math.pi * r2, rel=2e-3)
        found += 1
    assert found >= 3


def test_vertices_and_facets_on_a_plane() -> None:
    """A stepped block whose step lies exactly on a section plane: no crash, no gaps, the
    section there is the part just below or just above the step."""
    lower = trimesh.creation.box((30, 20, 1), transform=trimesh.transformations.translation_matrix(
        (0, 0, 0.5)))
    planes = layer_offsets(np.array([0.0, 6.0]), H) - H / 2
    step = float(planes[12])
    lower = trimesh.creation.box(bounds=[[-15, -10, 0], [15, 10, step]])
    upper = trimesh.creation.box(bounds=[[-5, -5, step], [5, 5, 6.0]])
    part = trimesh.boolean.union([lower, upper], engine="manifold")
    assert part.is_watertight
    placed = placed_of(part)
    assert placed.vertices[:, 2].max() == 6.0 and step in set(placed.vertices[:, 2].tolist())
    layers = slice_layers(placed, Planar(), H)
    assert len(layers) == 30
    for layer in layers:
        c = layer.offset - H / 2
        area = layer.region.area
        assert layer.region.is_valid
        if c < step:
            assert area == pytest.approx(600.0)
        elif c > step:
            assert area == pytest.approx(100.0)
        else:
            assert area == pytest.approx(600.0) or area == pytest.approx(100.0)


def test_degenerate_facets_do_not_break_the_loops() -> None:
    """Zero-area facets (collinear corners closing a T-junction, and repeated corners) that
    reach the slicer unrepaired."""
    box_mesh = trimesh.creation.box((20, 20, 10))
    v = np.asarray(box_mesh.vertices, dtype=float)
    f = np.asarray(box_mesh.faces, dtype=np.int64)
    placed = placed_of(box_mesh)
    v = placed.vertices
    # split one side facet's edge with a midpoint: the facet becomes two, the neighbour across
    # that edge gets a zero-area facet (a, m, b) closing the T-junction
    a, b, c = f[0]
    m_idx = len(v)
    v2 = np.vstack([v, 0.5 * (v[a] + v[b])])
    f2 = np.vstack([f[1:], [[a, m_idx, c], [m_idx, b, c], [b, m_idx, a]], [[a, a, b]]])
    degenerate = PlacedMesh(trimesh.Trimesh(v2, f2, process=False), v2, f2,
                            placed.centre_xy, placed.volume, [], placed.bbox)
    for surface in (Planar(), QUADRATICS[0]):
        layers = slice_layers(degenerate, surface, H)
        reference = slice_layers(placed, surface, H)
        assert len(layers) == len(reference)
        for got, want in zip(layers, reference, strict=True):
            assert got.region.symmetric_difference(want.region).area < 1e-9


def test_open_mesh_small_gap_closes() -> None:
    m = trimesh.creation.icosphere(subdivisions=5, radius=10)
    whole = slice_layers(placed_of(m), Planar(), H)
    side = np.flatnonzero(np.abs(m.face_normals[:, 2]) < 0.3)[0]
    m.update_faces(np.arange(len(m.faces)) != side)  # one facet (< 1 mm) missing
    placed = placed_of(m)
    layers = slice_layers(placed, Planar(), H)
    assert any("closed" in w and "open section loops" in w for w in placed.warnings)
    assert len(layers) == len(whole)
    for got, want in zip(layers, whole, strict=True):
        assert got.region.is_valid
        assert got.region.symmetric_difference(want.region).area < 0.5


def test_open_mesh_large_gap_drops_the_chain_with_a_warning() -> None:
    m = trimesh.creation.box((20, 20, 10))
    side = np.flatnonzero(np.abs(m.face_normals[:, 0]) > 0.9)[0]
    m.update_faces(np.arange(len(m.faces)) != side)  # half a side missing: gaps up to 20 mm
    placed = placed_of(m)
    layers = slice_layers(placed, Planar(), H)
    assert len(layers) == 50
    assert "open section chains" in " ".join(placed.warnings)
    assert all(layer.region.is_valid for layer in layers)
    full = [layer for layer in layers if layer.region.area == pytest.approx(400.0)]
    assert 0 < len(full) < 50  # where the cut misses the hole the loop is whole


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sx=st.floats(2.0, 40.0), sy=st.floats(2.0, 40.0), sz=st.floats(1.0, 12.0),
    angle=st.floats(0.0, math.pi), a=st.floats(-0.03, 0.03),
    ratio=st.sampled_from([0.0, 0.3, 1.0]), dx=st.floats(-10, 10), dy=st.floats(-10, 10),
)
def test_random_boxes_match_analytic_sections(sx: float, sy: float, sz: float, angle: float,
                                              a: float, ratio: float, dx: float,
                                              dy: float) -> None:
    m = trimesh.creation.box((sx, sy, sz))
    m.apply_transform(trimesh.transformations.rotation_matrix(angle, (0, 0, 1)))
    local = affinity.rotate(box(-sx / 2, -sy / 2, sx / 2, sy / 2), angle, origin=(0, 0),
                            use_radians=True)
    surface: Surface = Planar() if abs(a) < 1e-3 else Quadratic(a, a * ratio, CX + dx, CY + dy)
    check_prism(m, local, sz, surface, tol_area=1e-3 * sx * sy + 0.05)


class Wavy:
    """A surface family the slicer does not know: S = a sin(x / L) cos(y / L) (mm)."""

    def __init__(self, a: float, length: float) -> None:
        self.a, self.length = a, length

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a * np.sin(np.asarray(x) / self.length) * np.cos(np.asarray(y) / self.length)

    def gradient(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v = np.asarray(x) / self.length, np.asarray(y) / self.length
        k = self.a / self.length
        return k * np.cos(u) * np.cos(v), -k * np.sin(u) * np.sin(v)

    @property
    def max_second_derivative(self) -> float:
        return 2 * self.a / self.length**2

    def spec(self) -> str:
        return "wavy"


def test_any_surface_family_slices_exactly() -> None:
    """The Surface protocol is enough: a new family gets refined, cut and its points put on
    the surface by Newton's method."""
    surface = Wavy(2.0, 6.0)
    assert isinstance(surface, Surface)
    m = trimesh.creation.box((30, 20, 8))
    placed = placed_of(m)
    prepared = prepare(placed, surface)
    offsets = layer_offsets(prepared.sheared, H) - H / 2
    rings = section_rings(prepared, offsets)
    plane = np.repeat(rings.plane, np.diff(rings.starts))
    pts = rings.points
    assert np.abs(pts[:, 2] - surface.height(pts[:, 0], pts[:, 1]) - offsets[plane]).max() < 1e-6
    # region against a dense point test: inside the box footprint and 0 <= S + c <= 8
    layers = slice_layers(placed, surface, H)
    gx, gy = np.meshgrid(np.linspace(CX - 15, CX + 15, 301), np.linspace(CY - 10, CY + 10, 201))
    cell = (30 / 300) * (20 / 200)
    for layer in layers[::7]:
        z = surface.height(gx, gy) + layer.offset - H / 2
        inside = (z >= 0) & (z <= 8)
        expected = inside[1:-1, 1:-1].sum() * cell + inside[[0, -1], :].sum() * cell / 2 \
            + inside[1:-1, [0, -1]].sum() * cell / 2
        assert layer.region.area == pytest.approx(expected, abs=0.02 * 600 + 0.5), layer.k


def test_shared_models_slice_to_their_volume(shared_models: Path) -> None:
    """The real models (broken ones included) slice, and the layers hold the part's volume."""
    for path in sorted(shared_models.glob("*.stl")):
        placed = place(load_mesh(path), PROFILE)
        surfaces: list[Surface] = [Planar()]
        if len(placed.faces) < 20_000:
            surfaces.append(Quadratic(-0.005, -0.005, CX, CY))
        for surface in surfaces:
            layers = slice_layers(placed, surface, H)
            assert all(layer.region.is_valid for layer in layers), path.name
            sliced = sum(layer.region.area for layer in layers) * H
            assert sliced == pytest.approx(placed.volume, rel=0.01), (path.name, surface.spec())


def test_part_z_range_over_xy_points() -> None:
    """Bottom and top of the part over XY points: a ball, a mushroom's overhang, a hole."""
    R = 10.0
    ball = placed_of(trimesh.creation.icosphere(subdivisions=5, radius=R))
    centre = ball.mesh.centroid
    rng = np.random.default_rng(1)
    r = R * np.sqrt(rng.random(2000)) * 0.98
    phi = rng.random(2000) * 2 * np.pi
    x, y = centre[0] + r * np.cos(phi), centre[1] + r * np.sin(phi)
    bottom, top = part_z_range(ball, x, y)
    half = np.sqrt(R * R - r * r)
    assert np.allclose(top, centre[2] + half, atol=0.02)
    assert np.allclose(bottom, centre[2] - half, atol=0.02)
    far_b, far_t = part_z_range(ball, np.array([centre[0] + R + 1, 0.0]), np.array([centre[1], 0]))
    assert np.isnan(far_b).all() and np.isnan(far_t).all()

    stem = trimesh.creation.box(bounds=[[-2, -2, 0], [2, 2, 5]])
    cap = trimesh.creation.box(bounds=[[-8, -8, 5], [8, 8, 7]])
    hole = trimesh.creation.cylinder(1.0, 30, sections=32)
    mushroom = trimesh.boolean.difference(
        [trimesh.boolean.union([stem, cap], engine="manifold"), hole], engine="manifold")
    placed = placed_of(mushroom)
    index = VerticalIndex(placed.vertices, placed.faces)
    gx, gy = np.meshgrid([CX - 6, CX - 1.5, CX], [CY - 6, CY])
    b, t = index.z_range(gx, gy)
    assert b.shape == gx.shape
    assert b[0, 0] == pytest.approx(5.0) and t[0, 0] == pytest.approx(7.0)  # under the cap
    assert b[1, 1] == pytest.approx(0.0) and t[1, 1] == pytest.approx(7.0)  # through the stem
    assert np.isnan(b[1, 2]) and np.isnan(t[1, 2])  # the hole


def test_absurd_curvature_is_refused_not_exploded() -> None:
    placed = placed_of(trimesh.creation.box((200, 200, 10)))
    with pytest.raises(SlicerInputError, match="too strongly curved"):
        slice_layers(placed, Quadratic(-50.0, -50.0, CX, CY), H)
    with pytest.raises(SlicerInputError, match="curvature"):
        slice_layers(placed, Wavy(float("inf"), 1.0), H)


@pytest.mark.parametrize("surface", [Quadratic(-0.02, 0.0, CX, CY), Quadratic(0.03, -0.01, CX, CY),
                                     Quadratic(-0.01, -0.01, CX + 7, CY), Wavy(1.5, 5.0)],
                         ids=lambda s: s.spec())
def test_refined_facets_are_flat_within_tolerance(surface: Surface) -> None:
    """Over every refined facet the surface departs from the plane through its corners by at
    most FLAT_TOL (sampled at random barycentric points), and the mesh stays closed."""
    m = trimesh.creation.cylinder(radius=15, height=10, sections=24)
    placed = placed_of(m)
    prepared = prepare(placed, surface)
    v, f = prepared.vertices, prepared.faces
    assert len(f) > len(placed.faces)
    refined = trimesh.Trimesh(v, f, process=False)
    assert refined.is_watertight and refined.is_winding_consistent  # conforming: no T-junctions
    assert refined.volume == pytest.approx(m.volume, rel=1e-9)
    rng = np.random.default_rng(0)
    lam = rng.dirichlet((1, 1, 1), size=(len(f), 4))  # (F, 4, 3)
    corners = v[f]  # (F, 3, 3)
    pts = np.einsum("fsk,fkd->fsd", lam, corners)
    s_corners = surface.height(corners[..., 0], corners[..., 1])  # (F, 3)
    chord = np.einsum("fsk,fk->fs", lam, s_corners)
    err = np.abs(surface.height(pts[..., 0], pts[..., 1]) - chord)
    assert err.max() <= FLAT_TOL
    if isinstance(surface, Quadratic) and surface.B == 0:
        # a cylindrical surface bends only across its axis: no facet was split along y alone
        d = np.roll(corners, -1, axis=1) - corners
        along_y = np.abs(d[..., 0]) < 1e-9
        assert np.abs(d[..., 1][along_y]).max() > 1.0


@pytest.mark.parametrize("surface", [Planar(), QUADRATICS[0]], ids=lambda s: s.spec())
def test_overlapping_bodies_slice_as_their_union(surface: Surface, tmp_path: Path) -> None:
    """Two closed boxes that overlap, as separate shells in one STL: loading merges them, so
    the overlap is material (even-odd alone would make it a hole)."""
    a = trimesh.creation.box(bounds=[[-10, -5, 0], [4, 5, 8]])
    b = trimesh.creation.box(bounds=[[-4, -5, 0], [10, 5, 8]])
    path = tmp_path / "overlap.stl"
    trimesh.util.concatenate([a, b]).export(path)
    loaded = load_mesh(path)
    assert any("merged 2" in w for w in loaded.warnings)
    check_prism(loaded.mesh, box(-10, -5, 10, 5), 8.0, surface, tol_area=0.25)


def test_solids_touching_along_faces_planar() -> None:
    """Three boxes sharing faces (differently triangulated), vertices merged: non-manifold
    edges where they meet. Planar regions are the union's, valid. (Curved layers through such
    internal walls are a known weakness: see the mesh module.)"""
    parts = [trimesh.creation.box(bounds=[[-10, -5, 0], [0, 5, 5]]),
             trimesh.creation.box(bounds=[[0, -5, 0], [10, 5, 5]]),
             trimesh.creation.box(bounds=[[-10, -5, 5], [10, 5, 8]])]
    m = trimesh.util.concatenate(parts)
    m.merge_vertices()
    check_prism(m, box(-10, -5, 10, 5), 8.0, Planar(), tol_area=1e-9)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rx=st.floats(0, math.pi), ry=st.floats(0, math.pi), rz=st.floats(0, math.pi),
       shape=st.sampled_from(["box", "cylinder", "torus"]), h=st.sampled_from([0.1, 0.2, 0.3]))
def test_random_rotations_agree_with_trimesh(rx: float, ry: float, rz: float, shape: str,
                                             h: float) -> None:
    """Any orientation: planar sections have trimesh's areas and as many holes."""
    if shape == "box":
        m = trimesh.creation.box((12, 7, 4))
    elif shape == "cylinder":
        m = trimesh.creation.cylinder(radius=4, height=9, sections=24)
    else:
        m = trimesh.creation.torus(major_radius=6, minor_radius=2, major_sections=24,
                                   minor_sections=12)
    m.apply_transform(trimesh.transformations.euler_matrix(rx, ry, rz))
    placed = placed_of(m)
    layers = slice_layers(placed, Planar(), h)
    heights = [layer.offset - h / 2 for layer in layers]
    sections = placed.mesh.section_multiplane(plane_origin=[0, 0, 0], plane_normal=[0, 0, 1],
                                              heights=heights)
    for layer, sec in zip(layers, sections, strict=True):
        expected = 0.0 if sec is None else sum(p.area for p in sec.polygons_full)
        assert layer.region.area == pytest.approx(expected, rel=1e-7, abs=1e-7), layer.k
        assert layer.region.is_valid


def test_papers_block_layers_parallel_its_curved_top() -> None:
    """The paper's test case: a block 20 mm in x, 30 mm in y, top z = 15 - 0.02 x^2, sliced
    with S = -0.02 x^2: z - S runs from 0 to exactly 15, so the top layer lies on the top
    itself, and layer c covers |x| <= sqrt(c / 0.02)."""
    x = np.linspace(-10, 10, 201)
    profile = Polygon([(-10, 0), (10, 0), *zip(x[::-1], 15 - 0.02 * x[::-1] ** 2, strict=True)])
    m = trimesh.creation.extrude_polygon(profile, 30.0)
    m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (1, 0, 0)))
    assert m.is_watertight and m.volume > 0
    placed = placed_of(m)
    surface = Quadratic(-0.02, 0.0, CX, CY)
    layers = slice_layers(placed, surface, H)
    assert len(layers) == 75
    assert layers[-1].offset == pytest.approx(15.0, abs=1e-6)
    for layer in layers:
        c = layer.offset - H / 2
        expected = 30.0 * 2 * min(10.0, math.sqrt(c / 0.02))
        assert layer.region.area == pytest.approx(expected, rel=2e-3), layer.k
        (poly,) = layer.region.geoms
        assert not poly.interiors


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31), n=st.integers(1, 60), snap=st.booleans(),
       curved=st.booleans())
def test_triangle_soup_never_crashes(seed: int, n: int, snap: bool, curved: bool) -> None:
    """Garbage in (random triangles sharing random corners, some degenerate, some lying in
    the section planes): valid regions out, no exception."""
    rng = np.random.default_rng(seed)
    v = rng.uniform(0, 10, size=(max(3, n // 2), 3))
    if snap:  # corners exactly on planes and duplicated
        v[:, 2] = np.round(v[:, 2] / H) * H + H / 2
    f = rng.integers(0, len(v), size=(n, 3))
    m = trimesh.Trimesh(v, f, process=False)
    lo = v.min(axis=0)
    hi = v.max(axis=0)
    vp = v + np.array([CX - (lo[0] + hi[0]) / 2, CY - (lo[1] + hi[1]) / 2, -lo[2]])
    placed = PlacedMesh(m, vp, f.astype(np.int64), np.array([CX, CY]), 0.0, [],
                        np.array([vp.min(axis=0), vp.max(axis=0)]))
    surface: Surface = Quadratic(-0.02, 0.01, CX, CY) if curved else Planar()
    layers = slice_layers(placed, surface, H)
    assert len(layers) >= 1
    assert all(isinstance(layer.region, MultiPolygon) and layer.region.is_valid
               for layer in layers)
