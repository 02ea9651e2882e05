"""`camber sim` settings: bad ones give one line and exit 2, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import run_camber


@pytest.mark.parametrize(("args", "needle"), [
    (["--faults", "bogus=1"], "unknown fault 'bogus'"),
    (["--faults", "corrupt=3"], "must be within 0..1"),
    (["--faults", "garbage=0.1"], "Dobot only"),
    (["--baud", "-5"], "--baud"),
    (["--time-scale", "-1"], "--time-scale"),
    (["--profile", "no-such-printer"], "unknown profile"),
    (["--link", "/nonexistent-dir/ttySIM"], "folder does not exist"),
    (["--log", "/nonexistent-dir/x.jsonl"], "cannot write the log"),
])
def test_bad_settings_exit_2_with_one_line(args: list[str], needle: str) -> None:
    r = run_camber("sim", "marlin", *args, timeout=30)
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and needle in lines[0]


def test_dobot_stock_needs_an_arm_profile() -> None:
    r = run_camber("sim", "dobot", "--profile", "marlin-generic", timeout=30)
    assert r.returncode == 2 and "kind arm" in r.stderr


def test_dobot_refuses_marlin_faults() -> None:
    r = run_camber("sim", "dobot", "--faults", "drop-ok=0.1", timeout=30)
    assert r.returncode == 2 and "Marlin only" in r.stderr


def test_link_that_is_a_regular_file_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("keep me")
    r = run_camber("sim", "marlin", "--link", str(target), timeout=30)
    assert r.returncode == 2 and "not a symlink" in r.stderr
    assert target.read_text() == "keep me"


def test_help_lists_the_flags() -> None:
    r = run_camber("sim", "--help", timeout=30)
    assert r.returncode == 0
    for flag in ("--link", "--baud", "--latency-ms", "--faults", "--seed", "--log",
                 "--time-scale", "--profile", "--advanced-ok", "--firmware"):
        assert flag in r.stdout
