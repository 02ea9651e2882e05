"""`camber print` end to end against `camber sim marlin`."""

from __future__ import annotations

from pathlib import Path

from simproc import sim_factory  # noqa: F401  (fixture)
from stream_jobs import check_delivery, write_job

from conftest import run_camber


def test_print_streams_a_file_and_summarises(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin")
    job = write_job(tmp_path / "part.gcode", 1500)
    r = run_camber("print", str(tmp_path / "part.gcode"), "--port", sim.port, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"done: {len(job)}/{len(job)} lines, 0 resends")
    assert "lines/s" in r.stdout
    assert check_delivery(job, sim.commands()).complete


def test_print_failure_is_one_line_exit_1(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    sim = sim_factory("marlin", args=["--faults", "reset-at=200"])
    write_job(tmp_path / "part.gcode", 1500)
    r = run_camber("print", str(tmp_path / "part.gcode"), "--port", sim.port, timeout=60)
    assert r.returncode == 1
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "reset" in err[0] and err[0].startswith("error: ")


def test_bad_input_exit_2(tmp_path: Path) -> None:
    r = run_camber("print", str(tmp_path / "missing.gcode"), "--port", "/dev/null/x")
    assert r.returncode == 2 and "no such file" in r.stderr
    long = tmp_path / "long.gcode"
    long.write_text("G1 X1\nM117 " + "x" * 120 + "\n")
    r2 = run_camber("print", str(long), "--port", "/dev/null/x")
    assert r2.returncode == 2 and "line 2" in r2.stderr and len(r2.stderr.splitlines()) == 1


def test_unopenable_port_exit_1(tmp_path: Path) -> None:
    write_job(tmp_path / "p.gcode", 10)
    r = run_camber("print", str(tmp_path / "p.gcode"), "--port", str(tmp_path / "nope"))
    assert r.returncode == 1 and "cannot open" in r.stderr


def test_print_slices_an_stl_first(sim_factory, tmp_path: Path) -> None:  # noqa: F811
    import trimesh

    trimesh.creation.box(extents=(10, 10, 2)).export(tmp_path / "cube.stl")
    sim = sim_factory("marlin")
    r = run_camber("print", str(tmp_path / "cube.stl"), "--port", sim.port, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("done: ")
    cmds = sim.commands()
    assert any(c.startswith("G1 ") and " E" in c for c in cmds)  # it extruded
