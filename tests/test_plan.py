"""`camber plan`: the picture of the part, its layer surfaces, a layer's path, violations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from slicing_parts import export, paper_block

from camber.host.profiles import load
from camber.slicer.pipeline import SliceSettings, slice_model
from camber.slicer.plan import render_plan

from conftest import run_camber

PROFILE = load("marlin-generic")


@pytest.fixture(scope="module")
def block(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export(paper_block(top=6.0, lx=20.0, ly=10.0), tmp_path_factory.mktemp("p"), "block")


def _red_pixels(png: Path) -> int:
    import matplotlib.image

    img = matplotlib.image.imread(png)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 0.9) & (g < 0.15) & (b < 0.15)).sum())


def test_plan_draws_surfaces_and_the_layer_path(block: Path, tmp_path: Path) -> None:
    result = slice_model(block, PROFILE, SliceSettings(surface="quadratic:A=-0.02,B=0"))
    out = tmp_path / "plan.png"
    info = render_plan(result, out, layer=5)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert info["layer"] == 5 and info["violations"] == 0
    assert info["surface_curves"] >= 4
    assert info["toolpath_moves"] == int((result.toolpath.layer == 5).sum()) > 0
    assert _red_pixels(out) < 50  # no violation crosses (the outer wall is a thin red line)


def test_plan_marks_violations(block: Path, tmp_path: Path) -> None:
    steep = slice_model(block, PROFILE, SliceSettings(surface="quadratic:A=-0.2,B=0",
                                                      layer_height=0.3))
    assert not steep.report.ok
    out = tmp_path / "steep.png"
    info = render_plan(steep, out)
    assert info["violations"] == len(steep.report.violations) > 0
    assert info["layer"] == len(steep.toolpath.layer_offsets) // 2
    ok = tmp_path / "ok.png"
    render_plan(slice_model(block, PROFILE, SliceSettings(surface="quadratic:A=-0.02,B=0")), ok)
    assert _red_pixels(out) > 5 * max(_red_pixels(ok), 20)


def test_plan_command(block: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmd.png"
    r = run_camber("plan", str(block), "--surface", "quadratic:A=-0.02,B=0", "--layer", "3",
                   "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert "layer 3 shown" in r.stdout and "printable" in r.stdout
    assert out.stat().st_size > 10_000
    import matplotlib.image

    assert np.asarray(matplotlib.image.imread(out)).ndim == 3


@pytest.mark.parametrize(("args", "needle"), [
    (["--layer", "100000"], "out of range"),
    (["--layer", "-1"], "--layer"),
    (["--surface", "nope"], "surface"),
])
def test_plan_bad_input_is_one_line(block: Path, tmp_path: Path, args: list[str],
                                    needle: str) -> None:
    out = tmp_path / "bad.png"
    r = run_camber("plan", str(block), "-o", str(out), *args)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.splitlines()) == 1 and needle in r.stderr
    assert not out.exists()
