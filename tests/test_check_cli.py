"""`camber check`: the seed paper's block, the Magician's reach, `--json`, bad input; and
`camber slice` refusing what the check refuses."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray
from test_fit import heightfield_solid

from conftest import run_camber


def paper_top(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """The seed paper's test part: top z = 15 - 0.02 x^2 from the block's centre (mm)."""
    return 15.0 - 0.02 * x * x + 0.0 * y


@pytest.fixture(scope="module")
def paper_block(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("check") / "paper_block.stl"
    heightfield_solid(paper_top, 20.0, 30.0, nx=81, ny=7).export(path)
    return path


def test_paper_block_passes_with_its_surface(paper_block: Path) -> None:
    r = run_camber("check", str(paper_block), "--surface", "quadratic:A=-0.02,B=0")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "printable on marlin-generic" in r.stdout
    # slopes up to about 22 degrees against the head's 26.6
    m = re.search(r"surface max ([\d.]+) deg", r.stdout)
    assert m and 20.0 < float(m.group(1)) < 22.5


def test_paper_block_fails_with_a_steeper_surface(paper_block: Path) -> None:
    r = run_camber("check", str(paper_block), "--surface", "quadratic:A=-0.05,B=0",
                   "--layer-height", "0.3", "--limit", "100000")  # every record
    assert r.returncode == 3, r.stdout + r.stderr
    assert "NOT printable" in r.stdout and "more" not in r.stdout
    records = re.findall(r"layer (\d+) at x=([\d.]+) y=([\d.]+) z=([\d.]+): (.+?) collides by "
                         r"([\d.]+) mm", r.stdout)
    assert len(records) >= 20
    for layer, x, y, _, what, amount in records:
        assert what in ("nozzle cone", "nozzle hex", "heater block", "gantry")
        assert 95.0 <= float(x) <= 125.0 and 90.0 <= float(y) <= 130.0  # on the part
        assert float(amount) >= 0.05 and int(layer) >= 0
        # by hand: z = 15 - 0.05 x^2 first collides at the cone's edge (0.48 mm up at 0.98 mm
        # out) where 0.05 (1.96 |x| - 0.96) > 0.53, i.e. |x| > 5.9 mm from the centre
        assert abs(float(x) - 110.0) > 5.5, (x, y, what)
    # the summary per part names the worst place
    assert re.search(r"^  (nozzle cone|nozzle hex|heater block): \d+ moves in \d+ runs, layers "
                     r"\d+\.\.\d+; worst [\d.]+ mm at layer \d+ x=", r.stdout, re.M)


def test_json_report_of_the_steepest_surface(paper_block: Path) -> None:
    r = run_camber("check", str(paper_block), "--surface", "quadratic:A=-0.2,B=0", "--json",
                   "--layer-height", "0.3")
    assert r.returncode == 3, r.stderr
    data = json.loads(r.stdout)
    assert data["ok"] is False and data["profile"] == "marlin-generic"
    assert data["summary"]["violations"] == len(data["violations"]) > 0
    assert data["summary"]["check_time_s"] >= 0 and data["summary"]["slice_time_s"] > 0
    v = data["violations"][0]
    assert {"layer", "x", "y", "z", "what", "amount", "unit", "move", "count"} <= set(v)
    assert v["unit"] == "mm"
    # much steeper than A=-0.05 (slopes to 76 degrees): the heater block digs in by mm
    assert max(rec["amount"] for rec in data["violations"]) > 2.0
    assert len({rec["layer"] for rec in data["violations"]}) > 10


def test_json_report_when_printable(paper_block: Path) -> None:
    ok = run_camber("check", str(paper_block), "--surface", "quadratic:A=-0.02,B=0", "--json")
    assert ok.returncode == 0
    data = json.loads(ok.stdout)
    assert data["ok"] is True and data["violations"] == []
    assert data["summary"]["max_slope_deg"] < data["summary"]["head_slope_limit_deg"]


def test_magician_reach(tmp_path: Path) -> None:
    cube = tmp_path / "cube.stl"
    trimesh.creation.box(extents=[20, 20, 20]).export(cube)
    r = run_camber("check", str(cube), "--profile", "dobot-magician")
    assert r.returncode == 0, r.stdout + r.stderr
    tower = tmp_path / "tower.stl"  # 150 mm tall: its top is above what the arm reaches
    trimesh.creation.box(extents=[10, 10, 150]).export(tower)
    r = run_camber("check", str(tower), "--profile", "dobot-magician", "--layer-height", "0.4",
                   "--json")
    assert r.returncode == 3, r.stdout + r.stderr
    data = json.loads(r.stdout)
    whats = {v["what"] for v in data["violations"]}
    assert whats & {"joint J1", "joint J2", "joint J3", "joint J3-J2", "arm reach"}, whats
    joint = [v for v in data["violations"] if v["what"].startswith("joint")]
    assert all(v["unit"] == "deg" and v["amount"] > 0 for v in joint)
    assert min(v["z"] for v in data["violations"]) > -60 + 60  # only the upper part


def test_bad_input_is_one_line(tmp_path: Path, paper_block: Path) -> None:
    missing = tmp_path / "nope.stl"
    for args in (["check", str(missing)],
                 ["check", str(paper_block), "--surface", "quadratic:A=x"],
                 ["check", str(paper_block), "--profile", "no-such-printer"],
                 ["check", str(paper_block), "--layer-height", "-1"]):
        r = run_camber(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
        assert "Traceback" not in r.stderr


def test_slice_refuses_and_force_writes(paper_block: Path, tmp_path: Path) -> None:
    out = tmp_path / "steep.gcode"
    spec = "quadratic:A=-0.05,B=0"
    r = run_camber("slice", str(paper_block), "-o", str(out), "--surface", spec,
                   "--layer-height", "0.3")
    assert r.returncode == 3, r.stdout + r.stderr
    assert not out.exists()
    assert "collides by" in r.stderr
    r = run_camber("slice", str(paper_block), "-o", str(out), "--surface", spec, "--force",
                   "--layer-height", "0.3")
    assert r.returncode == 0, r.stderr
    head = out.read_text().splitlines()[:60]
    forced = [line for line in head if line.startswith(";camber FORCED:")]
    assert forced and "collides by" in forced[0], head[:20]


def test_auto_surface_reports_the_deviation(tmp_path: Path) -> None:
    dome = tmp_path / "dome.stl"
    # a square part with a paraboloid dome on top (slopes up to 21 degrees)
    heightfield_solid(lambda x, y: 3.0 + 0.012 * (200.0 - x * x - y * y), 20, 20, 41,
                      41).export(dome)
    r = run_camber("check", str(dome), "--surface", "auto", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads(r.stdout)
    info = data["auto_surface"]
    assert info["factor"] > 10
    assert data["surface"].startswith("quadratic:")
    text = run_camber("check", str(dome), "--surface", "auto")
    assert text.returncode == 0
    assert "auto surface: quadratic:" in text.stdout and "x smaller" in text.stdout
