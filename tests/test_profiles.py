"""Firmware profiles: every shipped one loads; every broken one fails with exit 2 and one line."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from camber.host import profiles
from camber.host.errors import CamberError

from conftest import run_camber

SHIPPED = ["marlin-generic", "ender-3", "dobot-magician", "dobot-magician-native"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_profile_loads(name: str) -> None:
    prof = profiles.load(name)
    assert prof.name == name
    r = run_camber("profiles", "show", name)
    assert r.returncode == 0, r.stderr
    shown = yaml.safe_load(r.stdout)
    assert shown["name"] == name
    assert shown["line_width"] == pytest.approx(1.2 * prof.nozzle_diameter)


def test_list_shows_all() -> None:
    r = run_camber("profiles")
    assert r.returncode == 0
    for name in SHIPPED:
        assert name in r.stdout


def test_marlin_generic_values() -> None:
    p = profiles.load("marlin-generic")
    assert (p.build_volume.x.max, p.build_volume.y.max, p.build_volume.z.max) == (220, 220, 250)
    assert p.bed_center == (110, 110)
    assert p.nozzle_diameter == 0.4 and p.filament_diameter == 1.75
    assert p.head.profile[0] == (0.5, 0.0)
    assert (2.5, 2.0) in p.head.profile and (4.0, 6.0) in p.head.profile
    assert (12.0, 6.0) in p.head.profile
    assert p.head.gantry_height == 25


def test_arm_profiles_have_arm() -> None:
    for name in ("dobot-magician", "dobot-magician-native"):
        p = profiles.load(name)
        assert p.kind == "arm" and p.arm is not None
        assert p.arm.rear_arm == 135 and p.arm.forearm == 147
    assert profiles.load("dobot-magician").protocol == "marlin"
    assert profiles.load("dobot-magician-native").protocol == "dobot"


def _base() -> dict:  # type: ignore[type-arg]
    return yaml.safe_load((profiles.shipped_dir() / "marlin-generic.yaml").read_text())


def _write(tmp_path: Path, data: object, name: str = "x.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def _one_line_error(path: Path, *needles: str) -> None:
    r = run_camber("profiles", "show", str(path))
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert str(path) in lines[0]
    for n in needles:
        assert n in lines[0], lines[0]


def test_wrong_type(tmp_path: Path) -> None:
    d = _base()
    d["nozzle_diameter"] = "wide"
    _one_line_error(_write(tmp_path, d), "nozzle_diameter")


def test_not_positive(tmp_path: Path) -> None:
    d = _base()
    d["nozzle_diameter"] = 0
    _one_line_error(_write(tmp_path, d), "nozzle_diameter: must be > 0")


def test_missing_field(tmp_path: Path) -> None:
    d = _base()
    del d["filament_diameter"]
    _one_line_error(_write(tmp_path, d), "filament_diameter", "missing")


def test_unknown_key(tmp_path: Path) -> None:
    d = _base()
    d["nozzle_diamter"] = 0.4
    _one_line_error(_write(tmp_path, d), "nozzle_diamter", "unknown key")


def test_nested_error_names_path(tmp_path: Path) -> None:
    d = _base()
    d["head"]["profile"] = [[4.0, 2.0], [0.5, 0.0]]
    _one_line_error(_write(tmp_path, d), "head", "sorted")


def test_not_yaml(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, "name: [unclosed\n  kind: : :\n"), "not valid YAML")


def test_not_a_mapping(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, "- just\n- a list\n"), "mapping")


def test_missing_file(tmp_path: Path) -> None:
    _one_line_error(tmp_path / "absent.yaml", "no such file")


def test_unknown_name() -> None:
    with pytest.raises(CamberError, match="unknown profile"):
        profiles.load("no-such-printer")


def test_bed_center_outside_volume(tmp_path: Path) -> None:
    d = _base()
    d["bed_center"] = [500, 110]
    _one_line_error(_write(tmp_path, d), "bed_center")


def test_arm_without_arm_section(tmp_path: Path) -> None:
    d = yaml.safe_load((profiles.shipped_dir() / "dobot-magician.yaml").read_text())
    del d["arm"]
    _one_line_error(_write(tmp_path, d), "arm")
