"""Benchmark: the clearance and reach check against the slicing time of the same job.

    python tests/bench/bench_clearance.py [--repeat N] [--quick]

Jobs: the 82k-facet icosphere (r 40 mm, 0.2 mm layers, 20 % infill, 2 perimeters) planar and
with quadratic:A=-0.005,B=-0.005; the seed paper's block (20 x 30 mm, top 15 - 0.02 x^2)
with A=-0.02 (passes) and A=-0.05 (fails: the exact heightmap path); 3DBenchy.stl from
../shared/models when present. For each: the slice time without the check, the check time
(median of N), their ratio, and how many moves the closed-form filter left to the exact test.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import trimesh

ROOT = Path(__file__).resolve().parents[2]


def paper_block(path: Path) -> Path:
    """The seed paper's test part as an STL (heightfield top, 81 x 7 grid)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from test_fit import heightfield_solid

    heightfield_solid(lambda x, y: 15.0 - 0.02 * x * x + 0.0 * y, 20.0, 30.0, 81, 7).export(path)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="skip the sphere jobs")
    args = ap.parse_args()

    from camber.host import profiles
    from camber.slicer.clearance import check_toolpath
    from camber.slicer.pipeline import SliceSettings, slice_model

    prof = profiles.load("marlin-generic")
    tmp = Path(tempfile.mkdtemp(prefix="bench_clearance_"))
    jobs: list[tuple[str, Path, str]] = []
    if not args.quick:
        sphere = tmp / "sphere.stl"
        trimesh.creation.icosphere(subdivisions=6, radius=40.0).export(sphere)
        jobs += [("sphere planar", sphere, "planar"),
                 ("sphere A=B=-0.005", sphere, "quadratic:A=-0.005,B=-0.005")]
    block = paper_block(tmp / "block.stl")
    jobs += [("paper block A=-0.02", block, "quadratic:A=-0.02,B=0"),
             ("paper block A=-0.05", block, "quadratic:A=-0.05,B=0")]
    benchy = ROOT.parent / "shared" / "models" / "3DBenchy.stl"
    if benchy.is_file():
        jobs.append(("3DBenchy planar", benchy, "planar"))

    print(f"{'job':24s} {'moves':>8s} {'slice s':>8s} {'check s':>8s} {'ratio':>6s} "
          f"{'exact moves':>12s} {'violations':>10s}")
    for name, path, surface in jobs:
        t0 = time.perf_counter()
        result = slice_model(path, prof, SliceSettings(surface=surface, infill=0.2,
                                                       perimeters=2))
        slice_s = time.perf_counter() - t0 - result.stage_times.get("clearance", 0.0)
        times = []
        for _ in range(max(args.repeat, 1)):
            t0 = time.perf_counter()
            report = check_toolpath(result.toolpath, prof, result.surface)
            times.append(time.perf_counter() - t0)
        check_s = statistics.median(times)
        s = report.summary
        print(f"{name:24s} {s['moves']:8d} {slice_s:8.2f} {check_s:8.3f} "
              f"{check_s / slice_s:6.2f} {s.get('exact_moves', 0):12d} "
              f"{len(report.violations):10d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
