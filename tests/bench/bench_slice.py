"""Benchmark of the slicer: stage times, the whole `camber slice` command, peak memory.

Run: `.venv/bin/python tests/bench/bench_slice.py [--repeat N]`.

Parts: trimesh.creation.icosphere(subdivisions=6, radius=40) (about 82k facets), 0.2 mm layers,
20% infill, 2 perimeters, planar and with quadratic:A=-0.005,B=-0.005; and
../shared/models/3DBenchy.stl when present. The whole command runs as a subprocess (start-up,
clearance check and writing the G-code included); its peak memory is the child's max RSS.
Reference on this machine (DESIGN.md): CuraEngine 4.13 slices the same sphere planar in 2.8 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BENCHY = ROOT.parent / "shared" / "models" / "3DBenchy.stl"
SURFACES = ["planar", "quadratic:A=-0.005,B=-0.005"]


def stages(model: Path, surface: str) -> dict[str, float]:
    """Stage times of one in-process slice plus G-code formatting (s)."""
    from camber.host.profiles import load
    from camber.slicer.pipeline import SliceSettings, gcode_bytes, slice_model

    profile = load("marlin-generic")
    t = time.perf_counter()
    result = slice_model(model, profile, SliceSettings(surface=surface, layer_height=0.2,
                                                       infill=0.2, perimeters=2))
    times = dict(result.stage_times)
    times["slice_total"] = time.perf_counter() - t
    t = time.perf_counter()
    data = gcode_bytes(result)
    times["gcode"] = time.perf_counter() - t
    times["gcode_MB"] = len(data) / 1e6
    times["moves"] = result.toolpath.n_moves
    times["violations"] = len(result.report.violations)
    return times


def command(model: Path, surface: str, out: Path) -> tuple[float, float, int]:
    """Wall time (s) and peak RSS (MB) of `camber slice` as a subprocess, and its exit code."""
    t = time.perf_counter()
    proc = subprocess.Popen([str(Path(sys.executable).parent / "camber"), "slice", str(model),
                             "-o", str(out), "--surface", surface, "--layer-height", "0.2",
                             "--infill", "0.2", "--perimeters", "2", "--force"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        print(f"  exit {proc.returncode}: {err.strip()[:300]}")
    return wall, usage.ru_maxrss / 1024.0, proc.returncode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="command runs per case (median)")
    args = ap.parse_args()
    import trimesh

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        sphere = d / "sphere.stl"
        mesh = trimesh.creation.icosphere(subdivisions=6, radius=40)
        mesh.export(sphere)
        cases = [(f"sphere ({len(mesh.faces)} facets)", sphere, s) for s in SURFACES]
        if BENCHY.exists():
            cases += [("3DBenchy", BENCHY, s) for s in SURFACES]
        for name, model, surface in cases:
            st = stages(model, surface)
            walls = []
            peaks = []
            for _ in range(args.repeat):
                wall, peak, _rc = command(model, surface, d / "out.gcode")
                walls.append(wall)
                peaks.append(peak)
            print(f"{name}, {surface}:")
            print("  stages (s): " + ", ".join(f"{k} {v:.3f}" for k, v in st.items()
                                               if k not in ("moves", "violations", "gcode_MB")))
            print(f"  moves {st['moves']:.0f}, G-code {st['gcode_MB']:.1f} MB, "
                  f"violations {st['violations']:.0f}")
            print(f"  camber slice (whole command): median {statistics.median(walls):.2f} s "
                  f"of {[round(w, 2) for w in walls]}; peak RSS {max(peaks):.0f} MB "
                  f"(CuraEngine planar sphere: 2.8 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
