"""Finding, reading and validating firmware profiles (YAML, read with yaml.safe_load).

A profile is chosen by name (a file `NAME.yaml` shipped in firmware_profiles/) or by path.
Every failure raises :class:`CamberError` with one line such as
`firmware_profiles/x.yaml: nozzle_diameter: must be > 0`.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from camber.slicer.profile import Profile

from .errors import CamberError
from .yamlfile import read_yaml

DEFAULT_PROFILE = "marlin-generic"


def shipped_dir() -> Path:
    """The folder of the profiles that ship with camber."""
    return Path(str(resources.files("camber.firmware_profiles")))


def shipped_names() -> list[str]:
    """Names of the shipped profiles, sorted."""
    return sorted(p.stem for p in shipped_dir().glob("*.yaml"))


def resolve(name_or_path: str | Path) -> tuple[Path, str]:
    """Return (file to read, name to show in messages) for a profile name or path."""
    text = str(name_or_path)
    candidate = Path(text).expanduser()
    looks_like_path = "/" in text or text.endswith((".yaml", ".yml"))
    if looks_like_path or candidate.is_file():
        return candidate, text
    shipped = shipped_dir() / f"{text}.yaml"
    if shipped.is_file():
        return shipped, f"firmware_profiles/{text}.yaml"
    known = ", ".join(shipped_names())
    raise CamberError(f"unknown profile (known: {known}; or give a path to a .yaml file)", text)


def format_validation_error(err: ValidationError) -> str:
    """One line for the first problem pydantic found (and how many more there are)."""
    errors = err.errors()
    first = errors[0]
    loc = ".".join(str(p) for p in first["loc"]) or "(top level)"
    kind = first["type"]
    ctx = first.get("ctx") or {}
    if kind == "missing":
        msg = "required field missing"
    elif kind == "extra_forbidden":
        msg = "unknown key"
    elif kind == "greater_than":
        msg = f"must be > {ctx.get('gt')}"
    elif kind == "greater_than_equal":
        msg = f"must be >= {ctx.get('ge')}"
    elif kind == "less_than_equal":
        msg = f"must be <= {ctx.get('le')}"
    elif kind == "less_than":
        msg = f"must be < {ctx.get('lt')}"
    elif kind == "value_error":
        msg = str(ctx.get("error", first["msg"]))
    else:
        msg = first["msg"][0].lower() + first["msg"][1:]
        if "input" in first and not isinstance(first["input"], dict | list):
            msg += f" (got {first['input']!r})"
    more = f" (and {len(errors) - 1} more problems)" if len(errors) > 1 else ""
    return f"{loc}: {msg}{more}"


def parse(data: Any, shown: str) -> Profile:
    """Validate already-loaded YAML data as a profile; `shown` names the source in errors."""
    if not isinstance(data, dict):
        raise CamberError("not a profile: expected a mapping of keys at the top level", shown)
    try:
        return Profile.model_validate(data)
    except ValidationError as err:
        raise CamberError(format_validation_error(err), shown) from None


def load(name_or_path: str | Path = DEFAULT_PROFILE) -> Profile:
    """Load and validate a profile by name or path."""
    path, shown = resolve(name_or_path)
    return parse(read_yaml(path, shown), shown)
