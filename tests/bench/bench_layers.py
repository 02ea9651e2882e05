"""Time the slicer's geometry stages: load + place + layers (with polygons).

A script, not a test: `python tests/bench/bench_layers.py [--repeat N] [--trimesh]`.

Parts: trimesh's icosphere (subdivisions 6, radius 40 mm, 81,920 facets), written to and read
back from a binary STL as `camber slice` would, and ../shared/models/3DBenchy.stl when present.
Surfaces: planar and quadratic:A=-0.005,B=-0.005 (centred), 0.2 mm layers. Prints the median
time of each stage over the repeats, the facet, layer and loop counts, and the peak resident
memory. `--trimesh` also times trimesh's own `mesh_multiplane` on the planar sphere (the
DESIGN.md reference: about 1.1 s against about 0.2 s for a vectorized intersection).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from camber.host.profiles import load as load_profile
from camber.slicer.layers import layer_offsets, prepare, section_rings
from camber.slicer.mesh import load_mesh, place
from camber.slicer.regions import build_regions
from camber.slicer.surfaces import Planar, Quadratic, Surface

ROOT = Path(__file__).resolve().parents[2]
BENCHY = ROOT.parent / "shared" / "models" / "3DBenchy.stl"
H = 0.2


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    """Run fn once; return its result and the wall time in seconds."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def bench_part(path: Path, repeat: int) -> None:
    """Time every stage on one STL file for both surfaces and print a table row each."""
    profile = load_profile("marlin-generic")
    loads = []
    for _ in range(repeat):
        loaded, t_load = timed(lambda: load_mesh(path))
        placed, t_place = timed(lambda: place(loaded, profile))  # noqa: B023
        loads.append((t_load, t_place))
    t_load = statistics.median(t for t, _ in loads)
    t_place = statistics.median(t for _, t in loads)
    print(f"\n{path.name}: {len(placed.faces):,} facets after repair; "
          f"load {t_load:.3f} s, place {t_place:.3f} s")
    cx, cy = placed.centre_xy
    surfaces: list[tuple[str, Surface]] = [
        ("planar", Planar()),
        ("quadratic:A=-0.005,B=-0.005", Quadratic(-0.005, -0.005, float(cx), float(cy))),
    ]
    print(f"  {'surface':30s} {'refine':>7s} {'cut+chain':>9s} {'polygons':>8s} {'layers':>7s}"
          f" {'total*':>7s}  facets  layers  loops  points")
    for name, surface in surfaces:
        rows = []
        for _ in range(repeat):
            prepared, t_prep = timed(lambda: prepare(placed, surface))  # noqa: B023
            offsets = layer_offsets(prepared.sheared, H)
            rings, t_cut = timed(lambda: section_rings(prepared, offsets - H / 2))  # noqa: B023
            regions, t_poly = timed(lambda: build_regions(rings, len(offsets)))  # noqa: B023
            rows.append((t_prep, t_cut, t_poly))
        t_prep, t_cut, t_poly = (statistics.median(col) for col in zip(*rows, strict=True))
        layers = t_prep + t_cut + t_poly
        print(f"  {name:30s} {t_prep:7.3f} {t_cut:9.3f} {t_poly:8.3f} {layers:7.3f}"
              f" {t_load + t_place + layers:7.3f}  {len(prepared.faces):6d}  {len(offsets):6d}"
              f"  {rings.count:5d}  {len(rings.points):6d}")
        area = sum(r.area for r in regions) * H
        print(f"  {'':30s} sum(area) * h = {area:,.1f} mm^3, part volume {placed.volume:,.1f}")
    print("  * total = load + place + layers (refine + cut and chain + polygons)")


def bench_trimesh(path: Path) -> None:
    """trimesh's mesh_multiplane on the planar part, for comparison (3-D segments only)."""
    mesh = trimesh.load(path, force="mesh")
    lo, hi = mesh.bounds[:, 2]
    heights = np.arange(lo + H / 2, hi, H) - lo
    _, t = timed(lambda: trimesh.intersections.mesh_multiplane(
        mesh, [0, 0, lo], [0, 0, 1], heights))
    print(f"\ntrimesh mesh_multiplane, {len(heights)} planes on {path.name}: {t:.3f} s "
          "(segments only, no loops or polygons)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per stage (median shown)")
    parser.add_argument("--trimesh", action="store_true", help="also time mesh_multiplane")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        sphere = Path(tmp) / "sphere-r40-s6.stl"
        trimesh.creation.icosphere(subdivisions=6, radius=40).export(sphere)
        bench_part(sphere, args.repeat)
        if args.trimesh:
            bench_trimesh(sphere)
    if BENCHY.is_file():
        bench_part(BENCHY, args.repeat)
    else:
        print(f"\n({BENCHY} not present: skipped)")
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(f"\npeak resident memory: {peak_kib / 1024:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
