"""The daemon's YAML config: defaults, validation with one-line errors, flags override."""

from __future__ import annotations

from pathlib import Path

import pytest

from camber.host import config
from camber.host.errors import CamberError


def test_defaults_work_with_no_file(tmp_path: Path) -> None:
    cfg = config.load(None)
    assert cfg.printer.port == "sim"
    assert cfg.api.listen == "127.0.0.1:8765"
    assert cfg.inbox_dir() == cfg.data_dir() / "inbox"


def test_file_paths_relative_to_file_and_flags_override(tmp_path: Path) -> None:
    f = tmp_path / "conf" / "camber.yaml"
    f.parent.mkdir()
    f.write_text("data: d\ninbox: {path: in, stable_s: 0.2}\nprinter: {port: /dev/ttyUSB0}\n"
                 "jobs: {require_confirmation: true}\n")
    cfg = config.load(f)
    assert cfg.data_dir() == f.parent / "d"
    assert cfg.inbox_dir() == f.parent / "in"
    assert cfg.jobs.require_confirmation is True
    cfg2 = config.apply_overrides(cfg, printer="sim", api="127.0.0.1:0", key="k" * 10)
    assert cfg2.printer.port == "sim" and cfg2.api.listen == "127.0.0.1:0"
    assert cfg2.inbox.stable_s == 0.2


@pytest.mark.parametrize(("text", "expect"), [
    ("api: {listen: nowhere}\n", "api.listen"),
    ("api: {lisen: 1}\n", "api.lisen: unknown key"),
    ("jobs: {on_shutdown: explode}\n", "jobs.on_shutdown"),
    ("inbox: {stable_s: -1}\n", "inbox.stable_s: must be >= 0"),
    ("- a\n- b\n", "mapping"),
    ("api: [\n", "not valid YAML"),
    ("!!python/object/apply:os.system ['true']\n", "not valid YAML"),
])
def test_bad_config_one_line(tmp_path: Path, text: str, expect: str) -> None:
    f = tmp_path / "config.yaml"
    f.write_text(text)
    with pytest.raises(CamberError) as info:
        config.load(f)
    line = info.value.line()
    assert "\n" not in line and line.startswith(str(f)) and expect in line


def test_serve_bad_config_exits_2(tmp_path: Path, camber) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "config.yaml"
    f.write_text("api: {listen: 5}\n")
    r = camber("serve", "--config", str(f), "--data", str(tmp_path / "d"), timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error: ") and "api.listen" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_systemd_unit() -> None:
    """The unit file runs `camber serve` with a config, stops it with SIGTERM, and (where
    systemd-analyze exists) has no problem but the absent install path."""
    import configparser
    import shutil
    import subprocess

    unit = Path(__file__).resolve().parent.parent / "host" / "systemd" / "camber.service"
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.read_string(unit.read_text())
    exec_start = cp["Service"]["ExecStart"]
    assert " serve --config " in exec_start and exec_start.split()[0].endswith("/camber")
    assert cp["Service"]["KillSignal"] == "SIGTERM"
    assert cp["Install"]["WantedBy"] == "multi-user.target"
    tool = shutil.which("systemd-analyze")
    if tool:
        r = subprocess.run([tool, "verify", str(unit)], capture_output=True, text=True,
                           timeout=60)
        problems = [ln for ln in (r.stdout + r.stderr).splitlines()
                    if ln.strip() and "is not executable" not in ln]
        assert problems == []
