"""Mesh input: reading, repair, refusal of unusable files, placement on the bed."""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camber.host.profiles import load as load_profile
from camber.slicer.errors import SlicerInputError
from camber.slicer.layers import slice_layers
from camber.slicer.mesh import LoadedMesh, load_mesh, place
from camber.slicer.surfaces import Planar

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def profile():  # type: ignore[no-untyped-def]
    return load_profile("marlin-generic")


def _box(tmp_path: Path, name: str = "box.stl", **kw: object) -> Path:
    path = tmp_path / name
    trimesh.creation.box((20, 10, 5)).export(path, **kw)
    return path


def _refused(path: Path, words: str) -> str:
    with pytest.raises(SlicerInputError) as info:
        load_mesh(path)
    err = info.value
    assert err.path == str(path)
    assert words in err.problem
    assert "\n" not in str(err) and "Traceback" not in str(err)
    return err.problem


def test_binary_and_ascii_stl_read_alike(tmp_path: Path) -> None:
    binary = _box(tmp_path, "b.stl")
    ascii_ = _box(tmp_path, "a.stl", file_type="stl_ascii")
    assert ascii_.read_bytes().startswith(b"solid")
    for path in (binary, ascii_):
        loaded = load_mesh(path)
        assert len(loaded.mesh.faces) == 12
        assert loaded.mesh.is_watertight  # STL stores every facet's corners: merged on load
        assert loaded.volume == pytest.approx(1000.0)
        assert loaded.warnings == []


def test_obj_reads(tmp_path: Path) -> None:
    path = tmp_path / "part.obj"
    trimesh.creation.icosphere(subdivisions=2, radius=5).export(path)
    loaded = load_mesh(path)
    assert loaded.volume == pytest.approx(trimesh.creation.icosphere(2, 5).volume)


def test_3mf_reads_and_a_broken_one_says_why(tmp_path: Path) -> None:
    good = tmp_path / "part.3mf"
    trimesh.creation.box((10, 20, 5)).export(good)
    loaded = load_mesh(good)
    assert loaded.volume == pytest.approx(1000.0) and loaded.warnings == []
    bad = tmp_path / "bad.3mf"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    _refused(bad, ".3mf")


@pytest.mark.parametrize("content, words", [
    (b"", "empty file"),
    (b"   \n", "empty file"),
    (b"hello, I am not a mesh\n" * 20, "not an STL"),
    (bytes(range(256)) * 40, "not an STL"),
    (b"\0" * 80 + struct.pack("<I", 0), "no facets"),
    (b"solid empty\nendsolid empty\n", "no facets"),
])
def test_unusable_files_are_refused_in_one_line(tmp_path: Path, content: bytes,
                                                words: str) -> None:
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    _refused(path, words)


def test_half_written_binary_stl(tmp_path: Path) -> None:
    whole = _box(tmp_path).read_bytes()
    half = tmp_path / "half.stl"
    half.write_bytes(whole[: 84 + 50 * 5 + 17])
    problem = _refused(half, "truncated binary STL")
    assert "12 facets" in problem and "holds 5" in problem


def test_half_written_ascii_stl(tmp_path: Path) -> None:
    text = _box(tmp_path, file_type="stl_ascii").read_bytes()
    cut = tmp_path / "cut.stl"
    cut.write_bytes(text[: len(text) // 2])
    _refused(cut, "truncated ASCII STL")


def test_missing_directory_and_unknown_format(tmp_path: Path) -> None:
    _refused(tmp_path / "nope.stl", "no such file")
    _refused(tmp_path, "not a file")
    odd = tmp_path / "part.xyz123"
    odd.write_text("1 2 3\n")
    _refused(odd, "unknown mesh format")


def _write_binary(path: Path, tris: np.ndarray) -> None:
    """A binary STL of (F, 3, 3) float triangles (written by hand to allow NaN)."""
    rec = np.zeros(len(tris), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tris
    path.write_bytes(b"\0" * 80 + struct.pack("<I", len(tris)) + rec.tobytes())


def test_nan_coordinates_refused(tmp_path: Path) -> None:
    tris = trimesh.creation.box((1, 1, 1)).triangles.copy()
    tris[3, 1, 2] = np.nan
    path = tmp_path / "nan.stl"
    _write_binary(path, tris)
    _refused(path, "not finite")


def test_flat_and_zero_volume_meshes_refused(tmp_path: Path) -> None:
    flat = tmp_path / "flat.stl"
    _write_binary(flat, np.array([[[0, 0, 0], [10, 0, 0], [0, 10, 0]],
                                  [[10, 0, 0], [10, 10, 0], [0, 10, 0]]], dtype=float))
    _refused(flat, "zero thickness")
    sheet = tmp_path / "sheet.stl"  # one open bent sheet: thickness but no inside
    _write_binary(sheet, np.array([[[0, 0, 0], [10, 0, 0], [0, 10, 0]],
                                   [[10, 0, 0], [10, 10, 5], [0, 10, 0]]], dtype=float))
    _refused(sheet, "zero volume")
    degenerate = tmp_path / "degenerate.stl"
    _write_binary(degenerate, np.array([[[0, 0, 0], [10, 0, 0], [20, 0, 0]],
                                        [[0, 0, 0], [0, 0, 0], [0, 5, 9]]], dtype=float))
    _refused(degenerate, "zero area")


def test_repair_drops_degenerate_and_duplicate_facets(tmp_path: Path) -> None:
    box = trimesh.creation.box((10, 10, 10))
    tris = box.triangles
    extra = np.array([[tris[0, 0], tris[0, 0], tris[0, 1]]])  # two corners the same
    path = tmp_path / "dirty.stl"
    _write_binary(path, np.concatenate([tris, extra, tris[:2]]))
    loaded = load_mesh(path)
    assert len(loaded.mesh.faces) == 12
    assert loaded.mesh.is_watertight
    assert any("zero-area" in w for w in loaded.warnings)
    assert any("duplicate" in w for w in loaded.warnings)


def test_inside_out_mesh_is_turned(tmp_path: Path) -> None:
    box = trimesh.creation.box((10, 10, 10))
    path = tmp_path / "inside_out.stl"
    _write_binary(path, box.triangles[:, ::-1])
    loaded = load_mesh(path)
    assert loaded.volume == pytest.approx(1000.0)
    assert loaded.mesh.volume > 0
    assert any("inside out" in w for w in loaded.warnings)


def test_inverted_face_model_is_fixed() -> None:
    loaded = load_mesh(DATA / "inverted_face.stl")
    assert "fixed inconsistent facet winding" in loaded.warnings
    m = loaded.mesh
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert loaded.volume == pytest.approx(134234.0, rel=1e-4)


def test_extra_surface_model_slices_with_a_warning(profile) -> None:  # type: ignore[no-untyped-def]
    loaded = load_mesh(DATA / "extra_surface.stl")
    assert any("not watertight" in w for w in loaded.warnings)
    # the loose open surface encloses nothing: the volume is the closed body's
    closed = [b for b in loaded.mesh.split(only_watertight=False) if b.is_watertight]
    assert loaded.volume == pytest.approx(sum(b.volume for b in closed), rel=1e-9)
    placed = place(loaded, profile)
    layers = slice_layers(placed, Planar(), 0.2)
    sliced = sum(layer.region.area for layer in layers) * 0.2
    assert sliced == pytest.approx(loaded.volume, rel=2e-3)
    assert any("open section chains" in w for w in placed.warnings)


def test_placement_centres_and_grounds(profile) -> None:  # type: ignore[no-untyped-def]
    m = trimesh.creation.cylinder(radius=5, height=12, sections=32)
    m.apply_translation((-40.0, 17.0, 33.0))
    loaded = LoadedMesh(m, "cyl")
    placed = place(loaded, profile)
    lo, hi = placed.bbox
    assert np.allclose((lo[:2] + hi[:2]) / 2, profile.bed_center, atol=1e-12)
    assert lo[2] == profile.bed_z
    assert np.array_equal(placed.centre_xy, np.asarray(profile.bed_center, dtype=float))
    assert placed.vertices.shape == (len(m.vertices), 3) and placed.vertices.dtype == np.float64
    assert placed.faces.dtype == np.int64
    assert placed.volume == pytest.approx(m.volume)
    assert np.allclose(placed.mesh.vertices, placed.vertices)
    other = profile.model_copy(update={"bed_center": (30.0, 40.0), "bed_z": 2.5})
    placed2 = place(loaded, other)
    lo2, hi2 = placed2.bbox
    assert np.allclose((lo2[:2] + hi2[:2]) / 2, (30.0, 40.0)) and lo2[2] == 2.5


def test_shared_models_load(shared_models: Path) -> None:
    for path in sorted(shared_models.glob("*.stl")):
        loaded = load_mesh(path)
        assert loaded.volume > 0, path.name


def test_small_hole_is_filled(tmp_path: Path) -> None:
    box = trimesh.creation.box((10, 10, 10))
    path = tmp_path / "holed.stl"
    _write_binary(path, box.triangles[:11])  # one facet missing
    loaded = load_mesh(path)
    assert loaded.mesh.is_watertight
    assert loaded.volume == pytest.approx(1000.0)
    assert any("filled holes" in w for w in loaded.warnings)


def test_ascii_stl_in_any_encoding_and_binary_with_solid_header(tmp_path: Path) -> None:
    text = _box(tmp_path, "a.stl", file_type="stl_ascii").read_bytes()
    latin = tmp_path / "latin.stl"
    latin.write_bytes(text.replace(b"solid", b"solid caf\xe9 \xff", 1))
    assert load_mesh(latin).volume == pytest.approx(1000.0)
    binary = bytearray(_box(tmp_path, "b.stl").read_bytes())
    binary[:80] = b"solid exported by a CAD program".ljust(80, b" ")
    tricky = tmp_path / "tricky.stl"
    tricky.write_bytes(bytes(binary))
    assert load_mesh(tricky).volume == pytest.approx(1000.0)


def test_no_extension_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "part"
    path.write_bytes(_box(tmp_path).read_bytes())
    _refused(path, "no file name extension")


def test_zero_area_facet_closing_a_t_junction_is_kept(tmp_path: Path) -> None:
    """Split one facet at the midpoint m of its edge ab; the neighbour across ab keeps ab, and
    the zero-area facet (b, m, a) closes the T-junction: dropping it would open the mesh."""
    box = trimesh.creation.box((10, 10, 10))
    v = box.vertices
    a, b, c = box.faces[0]
    m = 0.5 * (v[a] + v[b])
    tris = np.concatenate([box.triangles[1:],
                           np.array([[v[a], m, v[c]], [m, v[b], v[c]], [v[b], m, v[a]]])])
    path = tmp_path / "tjunction.stl"
    _write_binary(path, tris)
    loaded = load_mesh(path)
    assert "kept 1 zero-area facets that close the mesh" in loaded.warnings
    assert loaded.mesh.is_watertight
    assert loaded.volume == pytest.approx(1000.0)


def test_internal_wall_between_twin_facets_cancels(tmp_path: Path) -> None:
    """Two boxes sharing a face with the same triangulation: the two facing facets of each pair
    cancel, leaving one closed solid."""
    a = trimesh.creation.box(bounds=[[0, 0, 0], [10, 10, 10]])
    tris_a = a.triangles
    wall = np.abs(tris_a[:, :, 0] - 10).max(axis=1) < 1e-9  # a's facets at x = 10
    b_tris = tris_a.copy()
    b_tris[:, :, 0] = 20 - b_tris[:, :, 0]  # mirror in x = 10 ...
    b_tris = b_tris[:, ::-1]  # ... and turn the facets outwards again
    assert np.allclose(np.sort(b_tris[wall].reshape(-1, 3), axis=0),
                       np.sort(tris_a[wall].reshape(-1, 3), axis=0))
    path = tmp_path / "twins.stl"
    _write_binary(path, np.concatenate([tris_a, b_tris]))
    loaded = load_mesh(path)
    assert "removed 2 internal walls (facet pairs facing each other)" in loaded.warnings
    assert loaded.mesh.is_watertight
    assert loaded.volume == pytest.approx(2000.0)


def test_overlapping_shells_merge_but_cavities_stay(tmp_path: Path) -> None:
    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((5, 5, 5))
    path = tmp_path / "overlap.stl"
    trimesh.util.concatenate([a, b]).export(path)
    loaded = load_mesh(path)
    assert loaded.volume == pytest.approx(2000.0 - 125.0)
    assert loaded.mesh.is_watertight
    outer = trimesh.creation.icosphere(3, 10)
    inner = trimesh.creation.icosphere(3, 5)
    inner.invert()
    hollow = tmp_path / "hollow.stl"
    trimesh.util.concatenate([outer, inner]).export(hollow)
    loaded = load_mesh(hollow)
    assert loaded.warnings == []
    assert loaded.volume == pytest.approx(outer.volume + inner.volume)  # inner's is negative


_BOX_BIN = trimesh.creation.box((10, 10, 10)).export(file_type="stl")
_BOX_ASCII = trimesh.creation.box((10, 10, 10)).export(file_type="stl_ascii").encode()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(base=st.sampled_from(["bin", "ascii", "none"]),
       edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=20),
       cut=st.one_of(st.none(), st.integers(0, 10**6)), junk=st.binary(max_size=300),
       ext=st.sampled_from(["stl", "obj", "off", "ply", "3mf"]))
def test_corrupted_files_load_or_fail_in_one_line(tmp_path_factory: pytest.TempPathFactory,
                                                  caplog: pytest.LogCaptureFixture, base: str,
                                                  edits: list[tuple[int, int]],
                                                  cut: int | None, junk: bytes,
                                                  ext: str) -> None:
    data = bytearray(_BOX_BIN if base == "bin" else _BOX_ASCII if base == "ascii" else junk)
    for pos, byte in edits:
        if data:
            data[pos % len(data)] = byte
    if cut is not None and data:
        data = data[: cut % len(data)]
    path = tmp_path_factory.mktemp("fuzz") / f"part.{ext if base == 'none' else 'stl'}"
    path.write_bytes(bytes(data))
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        try:
            loaded = load_mesh(path)
        except SlicerInputError as err:
            assert "\n" not in str(err) and err.problem
        else:
            assert loaded.volume is not None and loaded.volume > 0
            assert np.isfinite(loaded.mesh.vertices).all()
    assert not caplog.records  # nothing from trimesh's logger reaches the terminal
