"""Reading, repairing and placing the part's mesh.

:func:`load_mesh` reads binary or ASCII STL (checked here first, so that a truncated or garbage
file gets a clear reason) and whatever else trimesh reads (OBJ, PLY, OFF, 3MF when trimesh's
optional lxml is there). Units are mm. It repairs what can be repaired -- merges
vertices, drops zero-area and duplicate facets, makes the winding consistent and the normals
point outwards -- and warns about what it could not repair but can still slice (an open or
non-manifold mesh). Everything it cannot use raises :class:`SlicerInputError` with one short line.

Several closed bodies that overlap or touch are merged into one solid (manifold3d through
trimesh.boolean), since even-odd slicing would make their overlap a hole; facet pairs on the
same corners facing each other (a wall between two touching bodies) cancel. A cavity (an
inward-facing inner shell) is left alone. Known weakness: bodies that touch along faces
triangulated differently share non-manifold edges and are not merged; planar layers still come
out right, curved layers crossing such an internal wall may show a sliver or hole along it.

:func:`place` moves the part onto the bed: XY bounding-box centre at the profile's bed centre,
lowest point at the profile's bed height.
"""

from __future__ import annotations

import contextlib
import io
import logging
import struct
import warnings as warnings_module
from collections.abc import Iterator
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
#: Coordinates beyond this (mm) are garbage or the wrong units.
MAX_COORD = 1e6
#: Vertices closer than this grid (mm) are merged.
MERGE_TOL = 1e-6


@dataclass
class LoadedMesh:
    """A repaired mesh as read from a file (the file's own coordinates, mm).

    Attributes:
        mesh: the repaired trimesh.
        path: the file it came from.
        warnings: what was repaired or could not be repaired, one short sentence each.
        volume: enclosed volume in mm^3 (closed bodies only for an open mesh); computed from
            `mesh` when not given.
    """

    mesh: trimesh.Trimesh
    path: str
    warnings: list[str] = field(default_factory=list)
    volume: float | None = None

    def __post_init__(self) -> None:
        if self.volume is None:
            self.volume = abs(float(self.mesh.volume))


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


def _read(path: Path, shown: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Read the file's raw triangles: (V, 3) vertices (mm) and (F, 3) faces, unprocessed."""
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
        if len(data) >= 84 and 84 + 50 * struct.unpack("<I", data[80:84])[0] == len(data):
            # a whole binary STL: trimesh's reader itself is fast, its generic load() is not
            from trimesh.exchange.stl import load_stl_binary

            raw = load_stl_binary(io.BytesIO(data))
            return (np.asarray(raw["vertices"], dtype=np.float64),
                    np.asarray(raw["faces"], dtype=np.int64))
        # ASCII STL: names and comments may be in any encoding; trimesh would need a charset
        # detector for anything but UTF-8, and the numbers are ASCII anyway
        data = data.decode("utf-8", errors="replace").encode("utf-8")
    elif ext in ("obj", "off"):
        # text formats: as for ASCII STL, any encoding will do
        data = data.decode("utf-8", errors="replace").encode("utf-8")
    if ext == "":
        raise SlicerInputError("no file name extension: cannot tell the mesh format "
                               "(use .stl, .obj or .3mf)", shown)
    if ext not in trimesh.available_formats():
        raise SlicerInputError(f"unknown mesh format '.{ext}' (use STL, OBJ or 3MF)", shown)
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=ext, force="mesh", process=False)
    except ModuleNotFoundError as err:
        raise SlicerInputError(f"cannot read .{ext}: trimesh needs the '{err.name}' package",
                               shown) from None
    except Exception as err:  # trimesh raises many exception types for broken files
        text = str(err).strip()
        reason = f": {text.splitlines()[0][:80]}" if text else ""
        raise SlicerInputError(f"cannot read as .{ext}: {err.__class__.__name__}{reason}",
                               shown) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise SlicerInputError("not a mesh (no triangles in the file)", shown)
    return (np.asarray(loaded.vertices, dtype=np.float64),
            np.asarray(loaded.faces, dtype=np.int64))


def _merge_vertices(vertices: NDArray[np.float64], faces: NDArray[np.int64],
                    tol: float = MERGE_TOL) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Merge vertices that fall on the same point of a `tol` (mm) grid; drop unused ones."""
    q = np.round(vertices / tol).astype(np.int64)
    # sort by one hash key instead of three (lexsort); equal points get equal keys, and rows
    # are compared below, so a hash collision can only leave two points unmerged
    with np.errstate(over="ignore"):
        key = (q[:, 0] * np.int64(-7046029254386353131) + q[:, 1] * np.int64(4354685564936845319)
               + q[:, 2] * np.int64(-4658895280553007687))
    order = np.argsort(key, kind="stable")
    qs = q[order]
    new = np.ones(len(q), dtype=bool)
    new[1:] = (qs[1:] != qs[:-1]).any(axis=1)
    ids = np.cumsum(new) - 1
    remap = np.empty(len(q), dtype=np.int64)
    remap[order] = ids
    merged = vertices[order[new]]
    used = np.zeros(len(merged), dtype=bool)
    f = remap[faces]
    used[f.ravel()] = True
    if not used.all():
        compact = np.cumsum(used) - 1
        merged, f = merged[used], compact[f]
    return merged, f


def _edge_keys(faces: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """(3F,) key of each facet's undirected edges (lo * n + hi), edge i = corners i, i+1."""
    a = faces.ravel()
    b = faces[:, [1, 2, 0]].ravel()
    return np.minimum(a, b) * n + np.maximum(a, b)


def _edge_stats(faces: NDArray[np.int64], n: int) -> tuple[int, int, bool]:
    """(open edges, non-manifold edges, consistent winding) of `faces` over `n` vertices.

    One sort of the half-edges: an edge used once is open, more than twice non-manifold; the
    winding is consistent when the two facets of every manifold edge run it in opposite
    directions.
    """
    if len(faces) == 0:
        return 0, 0, True
    a = faces.ravel()
    b = faces[:, [1, 2, 0]].ravel()
    keys = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(keys)
    ks = keys[order]
    start = np.flatnonzero(np.concatenate([[True], ks[1:] != ks[:-1]]))
    uses = np.diff(np.append(start, len(ks)))
    forward = (a < b)[order]
    pair = start[uses == 2]
    consistent = bool((forward[pair] != forward[pair + 1]).all())
    return int((uses == 1).sum()), int((uses > 2).sum()), consistent


def _opens_edges(faces: NDArray[np.int64], drop: NDArray[np.bool_], n: int) -> bool:
    """Whether dropping the facets marked in `drop` leaves an edge with one facet that had
    two or more."""
    a = faces.ravel()
    b = faces[:, [1, 2, 0]].ravel()
    _, edge, uses = np.unique(np.minimum(a, b) * n + np.maximum(a, b), return_inverse=True,
                              return_counts=True)
    dropped = np.bincount(edge.ravel(), weights=np.repeat(drop, 3), minlength=len(uses))
    left = uses - dropped.astype(np.int64)
    return bool(((left == 1) & (uses >= 2)).any())


def _edge_counts(faces: NDArray[np.int64], n: int) -> tuple[int, int]:
    """(open edges, non-manifold edges) of `faces` over `n` vertices."""
    n_open, n_bad, _ = _edge_stats(faces, n)
    return n_open, n_bad


def _consistent_winding(faces: NDArray[np.int64], n: int) -> bool:
    """Whether the two facets of every manifold edge run it in opposite directions."""
    return _edge_stats(faces, n)[2]


def _signed_volume(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> float:
    """Signed enclosed volume (mm^3), positive for outward-facing facets of a closed mesh."""
    t = vertices[faces] - vertices.mean(axis=0)
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def _bodies(faces: NDArray[np.int64], n: int) -> tuple[int, NDArray[np.int64]]:
    """Connected bodies: facets joined across manifold edges (two facets), as trimesh's split
    does. Returns (count, (F,) body label of each facet)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    keys = _edge_keys(faces, n)
    order = np.argsort(keys)
    ks = keys[order]
    start = np.flatnonzero(np.concatenate([[True], ks[1:] != ks[:-1]]))
    uses = np.diff(np.append(start, len(ks)))
    two = start[uses == 2]
    pairs = np.stack([order[two] // 3, order[two + 1] // 3], axis=1)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(faces), len(faces)))
    count, label = connected_components(graph, directed=False)
    return int(count), np.asarray(label, dtype=np.int64)


def _closed_volume(vertices: NDArray[np.float64], faces: NDArray[np.int64],
                   warnings: list[str]) -> float:
    """Volume of an open mesh (mm^3): its closed bodies, plus open ones that hole-filling
    closes; a loose open surface (no inside) counts nothing."""
    n = len(vertices)
    n_bodies, body = _bodies(faces, n)
    total = 0.0
    ignored = 0
    for b in range(n_bodies):
        fb = faces[body == b]
        if _edge_counts(fb, n)[0] == 0:
            total += abs(_signed_volume(vertices, fb))
            continue
        part = trimesh.Trimesh(vertices=vertices, faces=fb, process=False)
        part.remove_unreferenced_vertices()
        with contextlib.suppress(Exception):  # fill_holes is best effort
            part.fill_holes()
        if part.is_watertight:
            total += abs(float(part.volume))
        else:
            ignored += len(fb)
    if ignored:
        warnings.append(f"ignored {ignored} facets of open surfaces that enclose no volume")
    return total


def _union_bodies(mesh: trimesh.Trimesh, warnings: list[str]) -> trimesh.Trimesh | None:
    """One solid from closed bodies that touch or overlap (even-odd slicing would cut holes
    where they overlap, and walls where they touch); None when there is nothing to merge or
    it cannot be done (a body open or inside out, no boolean engine)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    count, body = _bodies(f, len(v))
    if count < 2:
        return None
    order = np.argsort(body, kind="stable")
    cuts = np.flatnonzero(np.diff(body[order])) + 1
    parts = np.split(f[order], cuts)
    tri = v[f[order]]  # (F, 3, 3), grouped by body
    lo = np.minimum.reduceat(tri.min(axis=1), np.append(0, cuts))  # (bodies, 3)
    hi = np.maximum.reduceat(tri.max(axis=1), np.append(0, cuts))
    overlap = np.asarray(((lo[:, None] <= hi[None] + MERGE_TOL)
                          & (lo[None] <= hi[:, None] + MERGE_TOL)).all(axis=2))
    np.fill_diagonal(overlap, False)
    if not overlap.any():
        return None
    solids = []
    for p in parts:
        if _edge_counts(p, len(v))[0] or _signed_volume(v, p) <= 0:
            return None  # an open body or a cavity (an inward shell): leave it to even-odd
        solid = trimesh.Trimesh(vertices=v, faces=p, process=False)
        solid.remove_unreferenced_vertices()
        solids.append(solid)
    try:
        merged = trimesh.boolean.union(solids, engine="manifold")
    except Exception:  # no manifold3d, or it refused the input: slice the bodies as they are
        warnings.append(f"{count} bodies touch or overlap and could not be merged")
        return None
    if not isinstance(merged, trimesh.Trimesh) or not merged.is_watertight or not len(
            merged.faces):
        return None
    warnings.append(f"merged {count} touching or overlapping bodies into one solid")
    return merged


def _drop_duplicates(faces: NDArray[np.int64], n: int,
                     warnings: list[str]) -> NDArray[np.int64]:
    """Facets on the same three corners: twins facing the same way are one facet; twins facing
    opposite ways are an internal wall between two bodies (touching solids) and cancel."""
    sf = np.sort(faces, axis=1)
    if n < 2_000_000:  # one int64 key per facet
        key = (sf[:, 0] * n + sf[:, 1]) * n + sf[:, 2]
        _, first, group, count = np.unique(key, return_index=True, return_inverse=True,
                                           return_counts=True)
    else:
        _, first, group, count = np.unique(sf, axis=0, return_index=True, return_inverse=True,
                                           return_counts=True)
    group = group.ravel()
    if (count == 1).all():
        return faces
    # orientation: rotate each facet so its smallest corner comes first; even if then ascending
    r = np.argmin(faces, axis=1)
    rows = np.arange(len(faces))
    even = faces[rows, (r + 1) % 3] < faces[rows, (r + 2) % 3]
    net = np.bincount(group, weights=np.where(even, 1.0, -1.0), minlength=len(count))
    keep = np.zeros(len(faces), dtype=bool)
    keep[first[count == 1]] = True
    # of a twin group keep one facet facing the majority's way, none if they cancel
    multi = np.flatnonzero(count > 1)
    want_even = net[group] > 0
    want_odd = net[group] < 0
    candidate = (count[group] > 1) & ((even & want_even) | (~even & want_odd))
    chosen = np.unique(group[candidate], return_index=True)[1]
    keep[np.flatnonzero(candidate)[chosen]] = True
    n_walls = int((net[multi] == 0).sum())
    n_dupes = int(len(faces) - keep.sum()) - 2 * n_walls
    if n_dupes > 0:
        warnings.append(f"dropped {n_dupes} duplicate facets")
    if n_walls:
        warnings.append(f"removed {n_walls} internal walls (facet pairs facing each other)")
    return faces[np.sort(np.flatnonzero(keep))]


def _repair(vertices: NDArray[np.float64], faces: NDArray[np.int64],
            shown: str) -> tuple[trimesh.Trimesh, float, list[str]]:
    """Merge, clean and orient the triangles; return the mesh, its volume and the warnings."""
    warnings: list[str] = []
    if len(faces) == 0 or len(vertices) == 0:
        raise SlicerInputError("empty mesh: no facets", shown)
    if not np.isfinite(vertices).all():
        raise SlicerInputError("vertex coordinates are not finite (NaN or infinity)", shown)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise SlicerInputError("vertices are not 3-D points", shown)
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
        raise SlicerInputError("facets refer to vertices that do not exist", shown)
    if np.abs(vertices).max() > MAX_COORD:
        raise SlicerInputError(f"coordinates beyond {MAX_COORD:g} mm: not a printable part "
                               "(wrong units or garbage numbers)", shown)

    v, f = _merge_vertices(vertices, faces)
    n = len(v)
    same = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    flat = (area <= MIN_FACET_AREA) & ~same
    keep = ~same & ~flat
    if flat.any() and _opens_edges(f[~same], flat[~same], n):
        # zero-area facets with three distinct corners close T-junctions: slicing needs them
        keep = ~same
        warnings.append(f"kept {int(flat.sum())} zero-area facets that close the mesh")
    if (~keep).any():
        warnings.append(f"dropped {int((~keep).sum())} zero-area facets")
    f = f[keep]
    if len(f) == 0:
        raise SlicerInputError("no usable facets (all have zero area)", shown)
    f = _drop_duplicates(f, n, warnings)
    if len(f) == 0:
        raise SlicerInputError("no usable facets (every facet cancels a twin)", shown)

    extent = v.max(axis=0) - v.min(axis=0)
    if (extent < MIN_EXTENT).any():
        raise SlicerInputError("flat mesh: zero thickness, nothing to slice", shown)

    n_open, n_bad, consistent = _edge_stats(f, n)
    volume = _signed_volume(v, f)
    mesh = trimesh.Trimesh(vertices=v, faces=f, process=False)
    if not consistent:
        with contextlib.suppress(Exception):  # a failed repair costs the repair only
            trimesh.repair.fix_normals(mesh, multibody=True)
        fixed = _consistent_winding(np.asarray(mesh.faces, dtype=np.int64), n)
        warnings.append("fixed inconsistent facet winding" if fixed
                        else "facet winding is inconsistent and could not be fixed")
        volume = _signed_volume(v, np.asarray(mesh.faces, dtype=np.int64))
    if n_open == 0 and volume < 0:
        # inside out as a whole (nested shells keep their relative orientation)
        mesh = trimesh.Trimesh(vertices=v, faces=np.asarray(mesh.faces)[:, ::-1], process=False)
        volume = -volume
        warnings.append("turned the mesh's facets outwards (it was inside out)")
    if n_open:
        filled = mesh.copy()
        with contextlib.suppress(Exception):  # best effort: trimesh fills small holes only
            filled.fill_holes()
        if filled.is_watertight:
            warnings.append(f"filled holes in the mesh ({n_open} open edges)")
            mesh = filled
            v = np.asarray(mesh.vertices, dtype=np.float64)
            n_open, n_bad = _edge_counts(np.asarray(mesh.faces, dtype=np.int64), len(v))
            volume = _signed_volume(v, np.asarray(mesh.faces, dtype=np.int64))
            if volume < 0:
                mesh.invert()
                volume = -volume
    if not n_open:
        merged = _union_bodies(mesh, warnings)
        if merged is not None:
            mesh = merged
            v = np.asarray(mesh.vertices, dtype=np.float64)
            n_open, n_bad = _edge_counts(np.asarray(mesh.faces, dtype=np.int64), len(v))
            volume = _signed_volume(v, np.asarray(mesh.faces, dtype=np.int64))
    if n_open or n_bad:
        warnings.append(f"mesh is not watertight ({n_open} open edges, {n_bad} non-manifold "
                        "edges); slicing it anyway")
    if n_open:
        volume = _closed_volume(v, np.asarray(mesh.faces, dtype=np.int64), warnings)
    if not abs(volume) > MIN_VOLUME:
        raise SlicerInputError("zero volume: the mesh encloses nothing to print", shown)
    return mesh, abs(volume), warnings


def load_mesh(path: str | Path) -> LoadedMesh:
    """Read and repair a mesh file (STL binary or ASCII, OBJ, 3MF, ...; mm).

    Raises:
        SlicerInputError: missing, unreadable, empty, truncated or garbage file; not a mesh;
            NaN coordinates; a mesh with zero thickness or volume.
    """
    shown = str(path)
    with _quiet():
        vertices, faces = _read(Path(path), shown)
        mesh, volume, warnings = _repair(vertices, faces, shown)
    return LoadedMesh(mesh=mesh, path=shown, warnings=warnings, volume=volume)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Keep trimesh's log messages (tracebacks of its fallbacks) and numpy's warnings about
    garbage numbers off the user's terminal: what matters becomes one SlicerInputError line."""
    log = logging.getLogger("trimesh")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        with np.errstate(all="ignore"), warnings_module.catch_warnings():
            warnings_module.simplefilter("ignore")
            yield
    finally:
        log.setLevel(level)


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
        volume=float(loaded.volume or 0.0), warnings=list(loaded.warnings), bbox=bbox,
        path=loaded.path,
    )
