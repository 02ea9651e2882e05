"""Generated test parts (trimesh), shared by the slicing tests. Units: mm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
import trimesh
from shapely.geometry.polygon import orient


def paper_block(a: float = -0.02, top: float = 15.0, lx: float = 20.0, ly: float = 30.0,
                n: int = 81) -> trimesh.Trimesh:
    """The paper's test block: lx in x, ly in y, top z = top + a x^2 (x from the centre)."""
    x = np.linspace(-lx / 2, lx / 2, n)
    z = top + a * x**2
    poly = shapely.Polygon(np.r_[np.c_[x, z], [[lx / 2, 0.0], [-lx / 2, 0.0]]])
    m = trimesh.creation.extrude_polygon(orient(poly), ly)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return m


def box_with_holes() -> trimesh.Trimesh:
    """A 30 x 20 x 8 box with two vertical through-holes (r 3 and r 4)."""
    outline = shapely.box(-15, -10, 15, 10).difference(shapely.Point(-7, 0).buffer(3, 32))
    outline = outline.difference(shapely.Point(7, 0).buffer(4, 32))
    return trimesh.creation.extrude_polygon(orient(outline), 8.0)


def export(mesh: trimesh.Trimesh, folder: Path, name: str) -> Path:
    """Write ``mesh`` as a binary STL ``folder/name.stl``."""
    path = folder / f"{name}.stl"
    mesh.export(path)
    return path
