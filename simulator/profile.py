"""The few firmware-profile values the simulator needs, read from the YAML file itself.

The simulator does not use camber.host's profile loader (a bug mirrored on both sides must not
make the tests pass): it reads `kind`, `build_volume` and `arm` with yaml.safe_load.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import SimulatorInputError


@dataclass(frozen=True)
class ArmGeometry:
    """Dobot Magician geometry: arm lengths and head offset in mm, joint limits in degrees."""

    rear_arm: float = 135.0
    forearm: float = 147.0
    head_radial: float = 50.0
    head_vertical: float = -75.0
    j1: tuple[float, float] = (-90.0, 90.0)
    j2: tuple[float, float] = (0.0, 85.0)
    j3: tuple[float, float] = (-10.0, 95.0)
    j3_minus_j2: tuple[float, float] = (-60.0, 80.0)


@dataclass(frozen=True)
class SimProfile:
    """Name, kind ("gantry" or "arm"), workspace ((min, max) per axis, mm) and arm geometry."""

    name: str
    kind: str
    workspace: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    arm: ArmGeometry | None
    bed_center: tuple[float, float]


def _profiles_dir() -> Path:
    import camber.firmware_profiles as fp

    return Path(fp.__file__).resolve().parent


def _range(data: Any, key: str, where: str) -> tuple[float, float]:
    try:
        lo, hi = float(data[key]["min"]), float(data[key]["max"])
    except (KeyError, TypeError, ValueError):
        raise SimulatorInputError(f"{key}: needs numeric min and max", where) from None
    if lo >= hi:
        raise SimulatorInputError(f"{key}: min must be below max", where)
    return lo, hi


def load_profile(name_or_path: str) -> SimProfile:
    """Load a shipped profile by name or a YAML file by path; SimulatorInputError if unusable."""
    path = Path(name_or_path)
    if not (name_or_path.endswith((".yaml", ".yml")) or "/" in name_or_path):
        path = _profiles_dir() / f"{name_or_path}.yaml"
        if not path.is_file():
            names = sorted(p.stem for p in _profiles_dir().glob("*.yaml"))
            raise SimulatorInputError(
                f"unknown profile (shipped: {', '.join(names)})", name_or_path)
    where = str(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise SimulatorInputError(f"cannot read the profile: {err.strerror}", where) from None
    except yaml.YAMLError as err:
        raise SimulatorInputError(f"not valid YAML: {str(err).splitlines()[0]}", where) from None
    if not isinstance(data, dict):
        raise SimulatorInputError("a profile must be a YAML mapping", where)
    bv = data.get("build_volume")
    if not isinstance(bv, dict):
        raise SimulatorInputError("build_volume: missing", where)
    workspace = (_range(bv, "x", where), _range(bv, "y", where), _range(bv, "z", where))
    kind = str(data.get("kind", "gantry"))
    arm: ArmGeometry | None = None
    if kind == "arm":
        raw = data.get("arm")
        if not isinstance(raw, dict):
            raise SimulatorInputError("arm: missing for kind arm", where)
        try:
            limits = raw["joint_limits"]
            offset = raw.get("head_offset", [0.0, 0.0])
            arm = ArmGeometry(
                rear_arm=float(raw["rear_arm"]), forearm=float(raw["forearm"]),
                head_radial=float(offset[0]), head_vertical=float(offset[1]),
                j1=_range(limits, "j1", where), j2=_range(limits, "j2", where),
                j3=_range(limits, "j3", where),
                j3_minus_j2=(_range(limits, "j3_minus_j2", where)
                             if "j3_minus_j2" in limits else (-360.0, 360.0)),
            )
        except (KeyError, TypeError, ValueError, IndexError):
            raise SimulatorInputError(
                "arm: needs rear_arm, forearm, head_offset and joint_limits", where) from None
    centre = data.get("bed_center", [0.0, 0.0])
    try:
        bed_center = (float(centre[0]), float(centre[1]))
    except (TypeError, ValueError, IndexError):
        raise SimulatorInputError("bed_center: needs [x, y]", where) from None
    return SimProfile(name=str(data.get("name", path.stem)), kind=kind, workspace=workspace,
                      arm=arm, bed_center=bed_center)
