"""`--surface auto`: the fit to the part's top, the flattening for the head, the deviation."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from camber.host import profiles
from camber.slicer.fit import auto_surface
from camber.slicer.head import HeadModel
from camber.slicer.mesh import PlacedMesh, load_mesh, place
from camber.slicer.pipeline import SliceSettings, slice_model
from camber.slicer.profile import Profile
from camber.slicer.surfaces import Planar, Quadratic

Top = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


def heightfield_solid(top: Top, sx: float, sy: float, nx: int = 61,
                      ny: int = 61) -> trimesh.Trimesh:
    """A closed solid over [-sx/2, sx/2] x [-sy/2, sy/2]: z from 0 up to top(x, y) (mm)."""
    xs = np.linspace(-sx / 2, sx / 2, nx)
    ys = np.linspace(-sy / 2, sy / 2, ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    top_v = np.column_stack([gx.ravel(), gy.ravel(), top(gx, gy).ravel()])
    bot_v = top_v.copy()
    bot_v[:, 2] = 0.0
    n = nx * ny
    idx = np.arange(n).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = [np.column_stack([a, b, c]), np.column_stack([a, c, d]),
             np.column_stack([a, c, b]) + n, np.column_stack([a, d, c]) + n]
    ring = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    p, q = ring, np.roll(ring, -1)
    faces += [np.column_stack([p, p + n, q]), np.column_stack([q, p + n, q + n])]
    mesh = trimesh.Trimesh(np.vstack([top_v, bot_v]), np.vstack(faces), process=True)
    mesh.fix_normals()
    assert mesh.is_watertight
    return mesh


def dome_of_revolution(radius: float, top: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                       n: int = 60) -> trimesh.Trimesh:
    """A solid of revolution: a disc of `radius` with top height top(r) (mm)."""
    r = np.linspace(0.0, radius, n)
    poly = np.vstack([[0.0, 0.0], [radius, 0.0], np.column_stack([r[::-1], top(r[::-1])])])
    return trimesh.creation.revolve(poly, sections=128)


def placed_from(mesh: trimesh.Trimesh, tmp_path: Path, name: str,
                profile: str = "marlin-generic") -> tuple[PlacedMesh, Profile]:
    path = tmp_path / f"{name}.stl"
    mesh.export(path)
    prof = profiles.load(profile)
    return place(load_mesh(path), prof), prof


def test_fit_recovers_an_elliptic_top(tmp_path: Path) -> None:
    def top(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return 12.0 - 0.01 * (x - 3.0) ** 2 - 0.004 * (y + 2.0) ** 2

    placed, prof = placed_from(heightfield_solid(top, 30, 40), tmp_path, "ell")
    surf, info = auto_surface(placed, prof, 0.2)
    assert isinstance(surf, Quadratic) and info["scale"] == 1.0
    fitted = info["fitted"]
    assert fitted["A"] == pytest.approx(-0.01, rel=0.02)
    assert fitted["B"] == pytest.approx(-0.004, rel=0.02)
    assert fitted["x0"] == pytest.approx(3.0, abs=0.1)
    assert fitted["y0"] == pytest.approx(-2.0, abs=0.1)
    assert fitted["rms_mm"] < 0.01
    assert info["spec"].startswith("quadratic:A=-0.01")


def test_paraboloid_dome_deviation_factor(tmp_path: Path) -> None:
    """The measured factor: a dome whose top is a paraboloid (slopes within the head's)."""
    dome = dome_of_revolution(30.0, lambda r: 3.0 + 0.008 * (900.0 - r * r))
    placed, prof = placed_from(dome, tmp_path, "para")
    _, info = auto_surface(placed, prof, 0.2)
    assert info["scale"] == 1.0
    auto, planar = info["top_deviation"], info["planar_top_deviation"]
    # planar: a sawtooth of the layer height over the whole top, h / sqrt(12) rms
    assert planar["best_phase_rms_mm"] == pytest.approx(0.2 / np.sqrt(12), rel=0.15)
    assert planar["steps"] > 30
    assert auto["best_phase_rms_mm"] < 0.01 and auto["steps"] < 1
    assert info["factor"] > 10
    assert info["factor"] == pytest.approx(planar["best_phase_rms_mm"] / auto["best_phase_rms_mm"])


def test_spherical_cap_deviation_factor(tmp_path: Path) -> None:
    """A spherical cap (not a paraboloid): the fit leaves a residual, still well under
    planar's stair steps."""
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=100.0)
    cap = sphere.slice_plane([0, 0, 92.0], [0, 0, 1], cap=True)
    placed, prof = placed_from(cap, tmp_path, "cap")
    _, info = auto_surface(placed, prof, 0.2)
    assert info["factor"] > 1.8
    assert info["steps_factor"] > 20


def test_steep_dome_is_flattened_until_the_head_clears(tmp_path: Path) -> None:
    dome = dome_of_revolution(20.0, lambda r: 2.0 + 0.025 * (400.0 - r * r))  # 45 deg at rim
    path = tmp_path / "steep.stl"
    dome.export(path)
    prof = profiles.load("marlin-generic")
    placed = place(load_mesh(path), prof)
    surf, info = auto_surface(placed, prof, 0.2)
    assert 0.2 < info["scale"] < 0.95
    limit = HeadModel.from_profile(prof).uniform_slope_limit_deg(0.05)
    assert info["max_slope_deg"] <= limit + 1e-6
    assert info["fitted"]["A"] == pytest.approx(-0.025, rel=0.05)
    assert isinstance(surf, Quadratic)
    assert surf.A / info["fitted"]["A"] == pytest.approx(info["scale"])
    # fewer stair steps than planar, and the sliced job passes the real check
    assert info["steps_factor"] > 0.9 / (1 - info["scale"])  # steps left: (1 - scale) x rise
    result = slice_model(path, prof, SliceSettings(surface="auto", infill=0.1))
    assert result.report.ok, result.report.lines()
    assert result.surface_info["spec"] == info["spec"]


def test_flat_top_stays_flat(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=[20, 30, 10])
    placed, prof = placed_from(box, tmp_path, "box")
    surf, info = auto_surface(placed, prof, 0.2)
    assert isinstance(surf, Planar | Quadratic)
    assert abs(info["fitted"]["A"]) < 1e-9 and abs(info["fitted"]["B"]) < 1e-9
    assert info["top_deviation"]["best_phase_rms_mm"] < 1e-6


def test_hidden_upward_faces_are_not_the_top(tmp_path: Path) -> None:
    """A flat-topped box with a closed cavity off centre: the cavity's floor faces up but lies
    under the lid, so it is not the top; the top is flat and auto keeps planar layers."""
    outer = trimesh.creation.box(extents=[20, 20, 20])
    cavity = trimesh.creation.box(extents=[6, 16, 12])
    cavity.apply_translation([-5.0, 0.0, 0.0])
    cavity.invert()
    part = trimesh.Trimesh(np.vstack([outer.vertices, cavity.vertices]),
                           np.vstack([outer.faces, cavity.faces + len(outer.vertices)]))
    placed, prof = placed_from(part, tmp_path, "cavity")
    surf, info = auto_surface(placed, prof, 0.2)
    assert abs(info["fitted"]["A"]) < 1e-6 and abs(info["fitted"]["B"]) < 1e-6
    assert isinstance(surf, Planar) and info["spec"] == "planar" and info.get("reason")


def test_curved_fit_no_better_than_planar_falls_back(tmp_path: Path) -> None:
    """A top of two flat terraces: a quadratic cannot follow it better than planar layers."""
    def top(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(x < 0, 10.0, 14.0) + 0.0 * y

    placed, prof = placed_from(heightfield_solid(top, 20, 20, 40, 21), tmp_path, "terrace")
    surf, info = auto_surface(placed, prof, 0.2)
    assert isinstance(surf, Planar) and info["spec"] == "planar"
    assert info["factor"] == pytest.approx(1.0)
