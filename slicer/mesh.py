"""Reading, repairing and placing the part's mesh.

:func:`load_mesh` reads binary or ASCII STL (checked here first, so that a truncated or garbage
file gets a clear reason) and whatever else trimesh reads (OBJ, PLY, OFF, 3MF when trimesh's
optional dependencies are there). Units are mm. It repairs what can be repaired -- merges
vertices, drops zero-area and duplicate facets, makes the winding consistent and the normals
point outwards -- and warns about what it could not repair but can still slice (an open or
non-manifold mesh). Everything it cannot use raises :class:`SlicerInputError` with one short line.

:func:`place` moves the part onto the bed: XY bounding-box centre at the profile's bed centre,
lowest point at the profile's bed height.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from .errors import SlicerInputError
from .profile import Profile

#: Facets whose area is below this (mm^2) count as degenerate and are dropped.
MIN_FACET_AREA = 1e-12
#: A part thinner than this in any axis (mm), or with less volume (mm^3), cannot be sliced.
MIN_EXTENT = 1e-6
MIN_VOLUME = 1e-9


@dataclass
class LoadedMesh:
    """A repaired mesh as read from a file (the file's own coordinates, mm).

    Attributes:
        mesh: the repaired trimesh.
        path: the file it came from.
        warnings: what was repaired or could not be repaired, one short sentence each.
    """

    mesh: trimesh.Trimesh
    path: str
    warnings: list[str] = field(default_factory=list)


@dataclass
class PlacedMesh:
    """The part in machine coordinates, ready to slice (mm).

    Attributes:
        mesh: the placed trimesh (shares nothing with the loaded one).
        vertices: (V, 3) float64 vertex positions.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        centre_xy: (2,) the XY bounding-box centre, equal to the profile's bed centre.
        volume: enclosed volume in mm^3 (trimesh's signed volume; an estimate if not watertight).
        warnings: the loader's warnings; later stages (layers) append theirs.
        bbox: (2, 3) [[xmin, ymin, zmin], [xmax, ymax, zmax]].
        path: the file the part came from ("" if none).
    """

    mesh: trimesh.Trimesh
    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    centre_xy: NDArray[np.float64]
    volume: float
    warnings: list[str]
    bbox: NDArray[np.float64]
    path: str = ""

    @property
    def watertight(self) -> bool:
        """Whether every edge is shared by exactly two facets."""
        return bool(self.mesh.is_watertight)


def _check_stl(data: bytes, shown: str) -> None:
    """Refuse an STL file that is neither a whole binary STL nor ASCII STL (`data`: the file)."""
    count = struct.unpack("<I", data[80:84])[0] if len(data) >= 84 else -1
    expected = 84 + 50 * count
    if count >= 0 and expected == len(data):
        if count == 0:
            raise SlicerInputError("empty STL: the file holds no facets", shown)
        return
    if data[:512].lstrip().startswith(b"solid"):
        if b"facet" not in data:
            raise SlicerInputError("empty STL: the file holds no facets", shown)
        if b"endsolid" not in data[-1024:]:
            raise SlicerInputError("truncated ASCII STL: no 'endsolid' at the end", shown)
        return
    if count > 0 and expected > len(data):
        held = (len(data) - 84) // 50
        if count > 2 * held + 16:
            raise SlicerInputError(
                f"not an STL file (a binary STL header would promise {count} facets, the file "
                f"has room for {held})", shown)
        raise SlicerInputError(
            f"truncated binary STL: its header says {count} facets, the file holds {held}", shown)
    if count > 0:
        return  # binary with trailing bytes: let trimesh judge
    raise SlicerInputError("not an STL file (neither binary nor ASCII STL)", shown)


def _read(path: Path, shown: str) -> trimesh.Trimesh:
    """Read the file into an unprocessed Trimesh, or raise SlicerInputError."""
    if not path.exists():
        raise SlicerInputError("no such file", shown)
    if not path.is_file():
        raise SlicerInputError("not a file", shown)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise SlicerInputError(f"cannot read: {err.strerror or err.__class__.__name__}",
                               shown) from None
    if not data.strip():
        raise SlicerInputError("empty file", shown)
    ext = path.suffix.lower().lstrip(".")
    if ext == "stl":
        _check_stl(data, shown)
    elif ext not in trimesh.available_formats():
        raise SlicerInputError(f"unknown mesh format '.{ext}' (use STL, OBJ or 3MF)", shown)
    try:
        import io

        loaded = trimesh.load(io.BytesIO(data), file_type=ext, force="mesh", process=False)
    except SlicerInputError:
        raise
    except ModuleNotFoundError as err:
        raise SlicerInputError(f"cannot read .{ext}: trimesh needs the '{err.name}' package",
                               shown) from None
    except Exception as err:  # trimesh raises many exception types for broken files
        reason = str(err).strip().splitlines()[0][:80] if str(err).strip() else ""
        raise SlicerInputError(
            f"cannot read as .{ext}: {err.__class__.__name__}{': ' + reason if reason else ''}",
            shown) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise SlicerInputError("not a mesh (no triangles in the file)", shown)
    return loaded


def _edge_use(faces: NDArray[np.int64]) -> NDArray[np.int64]:
    """How many facets use each distinct edge of `faces` (F, 3)."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return np.asarray(counts, dtype=np.int64)


def _open_edges(faces: NDArray[np.int64]) -> int:
    """Number of edges of `faces` (F, 3) used by one facet only."""
    return int((_edge_use(faces) == 1).sum()) if len(faces) else 0


def _repair(mesh: trimesh.Trimesh, shown: str) -> tuple[trimesh.Trimesh, list[str]]:
    """Merge, clean and orient the mesh; return it and the warnings."""
    warnings: list[str] = []
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or len(vertices) == 0:
        raise SlicerInputError("empty mesh: no facets", shown)
    if not np.isfinite(vertices).all():
        raise SlicerInputError("vertex coordinates are not finite (NaN or infinity)", shown)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
        raise SlicerInputError("facets refer to vertices that do not exist", shown)

    m = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    m.merge_vertices()
    n0 = len(m.faces)
    tri = m.vertices[m.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    same = ((m.faces[:, 0] == m.faces[:, 1]) | (m.faces[:, 1] == m.faces[:, 2])
            | (m.faces[:, 0] == m.faces[:, 2]))
    flat = (area <= MIN_FACET_AREA) & ~same
    keep = ~same & ~flat
    if flat.any() and _open_edges(m.faces[keep]) > _open_edges(m.faces[~same]):
        # zero-area facets with three distinct corners close T-junctions: slicing needs them
        keep = ~same
        warnings.append(f"kept {int(flat.sum())} zero-area facets that close the mesh")
    m.update_faces(keep)
    dropped = n0 - int(keep.sum())
    if dropped:
        warnings.append(f"dropped {dropped} zero-area facets")
    n1 = len(m.faces)
    m.update_faces(m.unique_faces())
    if len(m.faces) < n1:
        warnings.append(f"dropped {n1 - len(m.faces)} duplicate facets")
    m.remove_unreferenced_vertices()
    if len(m.faces) == 0:
        raise SlicerInputError("no usable facets (all have zero area)", shown)

    extent = m.vertices.max(axis=0) - m.vertices.min(axis=0)
    if (extent < MIN_EXTENT).any():
        raise SlicerInputError("flat mesh: zero thickness, nothing to slice", shown)

    consistent = bool(m.is_winding_consistent)
    try:
        trimesh.repair.fix_normals(m, multibody=True)
    except Exception:  # fix_normals needs a graph library; a failure only costs the repair
        warnings.append("could not fix facet orientation")
    if not consistent:
        if m.is_winding_consistent:
            warnings.append("fixed inconsistent facet winding")
        else:
            warnings.append("facet winding is inconsistent and could not be fixed")
    if not m.is_watertight:
        counts = _edge_use(m.faces)
        open_edges = int((counts == 1).sum())
        non_manifold = int((counts > 2).sum())
        warnings.append(
            f"mesh is not watertight ({open_edges} open edges, {non_manifold} non-manifold "
            "edges); slicing it anyway")
    volume = float(m.volume)
    if m.is_watertight and volume < 0:
        m.invert()
        volume = -volume
    if not abs(volume) > MIN_VOLUME:
        raise SlicerInputError("zero volume: the mesh encloses nothing to print", shown)
    return m, warnings


def load_mesh(path: str | Path) -> LoadedMesh:
    """Read and repair a mesh file (STL binary or ASCII, OBJ, 3MF, ...; mm).

    Raises:
        SlicerInputError: missing, unreadable, empty, truncated or garbage file; not a mesh;
            NaN coordinates; a mesh with zero thickness or volume.
    """
    shown = str(path)
    raw = _read(Path(path), shown)
    mesh, warnings = _repair(raw, shown)
    return LoadedMesh(mesh=mesh, path=shown, warnings=warnings)


def place(loaded: LoadedMesh, profile: Profile) -> PlacedMesh:
    """Move the part so that its XY bounding-box centre is at `profile.bed_center` and its
    lowest point at `profile.bed_z` (mm)."""
    src = np.asarray(loaded.mesh.vertices, dtype=np.float64)
    lo = src.min(axis=0)
    hi = src.max(axis=0)
    cx, cy = profile.bed_center
    shift = np.array([cx - 0.5 * (lo[0] + hi[0]), cy - 0.5 * (lo[1] + hi[1]),
                      profile.bed_z - lo[2]])
    vertices = src + shift
    # exact placement: the lowest vertex sits on the bed whatever the rounding
    vertices[:, 2] += profile.bed_z - vertices[:, 2].min()
    faces = np.array(loaded.mesh.faces, dtype=np.int64)
    m = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    bbox = np.array([vertices.min(axis=0), vertices.max(axis=0)])
    return PlacedMesh(
        mesh=m, vertices=vertices, faces=faces,
        centre_xy=np.array([float(cx), float(cy)]),
        volume=abs(float(m.volume)), warnings=list(loaded.warnings), bbox=bbox,
        path=loaded.path,
    )
