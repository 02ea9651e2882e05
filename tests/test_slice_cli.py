"""`camber slice` as a user runs it: exit codes, one-line errors, --stats, --force."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import trimesh
from slicing_parts import export, paper_block

from conftest import run_camber

STATS_KEYS = {"layers", "extrusion_moves", "filament_mm", "filament_mm3", "est_time_s",
              "max_slope_deg"}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("models")
    garbage = d / "garbage.stl"
    garbage.write_bytes(b"this is not a mesh\x00\x01\x02" * 10)
    empty = d / "empty.stl"
    empty.write_bytes(b"")
    return {
        "box": export(trimesh.creation.box((12.0, 10.0, 3.0)), d, "box"),
        "block": export(paper_block(top=6.0, lx=20.0, ly=10.0), d, "block"),
        "thin": export(trimesh.creation.box((0.3, 0.3, 4.0)), d, "thin"),
        "garbage": garbage,
        "empty": empty,
    }


def test_slice_writes_gcode_and_stats(models: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "box.gcode"
    stats = tmp_path / "stats.json"
    r = run_camber("slice", str(models["box"]), "-o", str(out), "--stats", str(stats),
                   "--perimeters", "3", "--infill", "0.3", "--top-layers", "2",
                   "--bottom-layers", "2", "--layer-height", "0.25")
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert "wrote" in r.stdout and "12 layers" in r.stdout
    text = out.read_text()
    assert ";LAYER:0\n" in text and ";LAYER:11\n" in text and ";LAYER:12\n" not in text
    data = json.loads(stats.read_text())
    assert set(data) >= STATS_KEYS
    assert data["layers"] == 12 and data["gcode_written"] is True
    assert data["filament_mm"] > 0 and data["est_time_s"] > 0
    assert data["max_slope_deg"] == 0.0
    assert '"perimeters": 3' in text and '"infill": 0.3' in text


def test_curved_slice_reports_its_slope(models: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "block.gcode"
    stats = tmp_path / "s.json"
    r = run_camber("slice", str(models["block"]), "-o", str(out), "--surface",
                   "quadratic:A=-0.02,B=0", "--stats", str(stats))
    assert r.returncode == 0, r.stderr
    data = json.loads(stats.read_text())
    assert 20.0 < data["max_slope_deg"] < 23.0  # atan(2 * 0.02 * 10) = 21.8 deg
    assert "quadratic:A=-0.02,B=0" in out.read_text()


@pytest.mark.parametrize(("args", "needle"), [
    (["MISSING"], "no such file"),
    (["garbage"], "garbage.stl"),
    (["empty"], "empty.stl"),
    (["box", "--surface", "wavy"], "surface"),
    (["box", "--surface", "quadratic:A=1"], "needs both A and B"),
    (["box", "--infill", "2"], "infill"),
    (["box", "--layer-height", "-1"], "layer height"),
    (["box", "--layer-height", "abc"], "layer-height"),
    (["box", "--perimeters", "-2"], "perimeters"),
    (["box", "--profile", "no-such-printer"], "unknown profile"),
    (["thin"], "nowhere wider than about one line width"),
    (["box", "--perimeters", "0", "--infill", "0", "--top-layers", "0", "--bottom-layers", "0"],
     "nothing to print"),
])
def test_bad_input_is_one_line_and_exit_2(models: dict[str, Path], tmp_path: Path,
                                          args: list[str], needle: str) -> None:
    model = str(tmp_path / "missing.stl") if args[0] == "MISSING" else str(models[args[0]])
    out = tmp_path / "x.gcode"
    r = run_camber("slice", model, "-o", str(out), *args[1:])
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_unwritable_output_is_exit_2(models: dict[str, Path], tmp_path: Path) -> None:
    r = run_camber("slice", str(models["box"]), "-o", str(tmp_path / "no" / "dir" / "x.gcode"))
    assert r.returncode == 2
    assert len(r.stderr.splitlines()) == 1 and "no such directory" in r.stderr


def test_violations_exit_3_without_gcode_and_force_writes_it(models: dict[str, Path],
                                                            tmp_path: Path) -> None:
    out = tmp_path / "steep.gcode"
    steep = ["--surface", "quadratic:A=-0.2,B=0", "--layer-height", "0.3"]
    r = run_camber("slice", str(models["block"]), "-o", str(out), *steep)
    assert r.returncode == 3, r.stderr
    assert not out.exists()
    assert "not printable" in r.stderr and "layer " in r.stderr
    r = run_camber("slice", str(models["block"]), "-o", str(out), *steep, "--force")
    assert r.returncode == 0, r.stderr
    header = out.read_text()[:5000]
    assert ";camber FORCED: written despite" in header
    assert "--force" in r.stderr


BROKEN = ["extra_surface.stl", "inverted_face.stl"]


@pytest.mark.parametrize("model", BROKEN)
def test_broken_models_slice_sanely_or_exit_2(shared_models: Path, tmp_path: Path,
                                              model: str) -> None:
    out = tmp_path / "broken.gcode"
    stats = tmp_path / "broken.json"
    r = run_camber("slice", str(shared_models / model), "-o", str(out), "--stats", str(stats),
                   "--infill", "1")
    assert "Traceback" not in r.stderr
    if r.returncode == 2:
        assert len(r.stderr.splitlines()) == 1 and model in r.stderr
        return
    assert r.returncode == 0, r.stderr
    data = json.loads(stats.read_text())
    # sane: a positive volume close to the repaired part's, every layer present
    assert data["layers"] > 10
    assert 0.9 < data["filament_mm3"] / data["part_volume_mm3"] < 1.1
    assert out.read_text().count(";LAYER:") == data["layers"]


def _run_with_tty_stderr(*args: str) -> tuple[int, str, str]:
    """Run camber with stderr on a pseudo-terminal (stdout a pipe): (code, stdout, stderr)."""
    import os
    import subprocess
    import sys

    master, slave = os.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "camber.host.cli", *args],
                            stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL,
                            env={**os.environ, "COLUMNS": "100", "TERM": "xterm"})
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    out = proc.stdout.read().decode() if proc.stdout else ""
    code = proc.wait(timeout=120)
    return code, out, b"".join(chunks).decode(errors="replace")


def test_progress_bar_on_a_terminal_only_after_the_mesh_loads(models: dict[str, Path],
                                                              tmp_path: Path) -> None:
    sphere = export(trimesh.creation.icosphere(subdivisions=4, radius=15.0), tmp_path, "sphere")
    code, out, err = _run_with_tty_stderr("slice", str(sphere), "-o", str(tmp_path / "s.gcode"))
    assert code == 0, err
    assert "wrote" in out
    assert "toolpaths" in err or "layers" in err or "lifting" in err  # the bar was drawn
    code, out, err = _run_with_tty_stderr("slice", str(models["garbage"]), "-o",
                                          str(tmp_path / "g.gcode"))
    assert code == 2
    lines = [x for x in err.replace("\r", "\n").splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "\x1b" not in err
    # and without a terminal there is no bar at all
    r = run_camber("slice", str(sphere), "-o", str(tmp_path / "s2.gcode"))
    assert r.returncode == 0 and r.stderr == ""
