"""Reading a YAML file (yaml.safe_load) with one-line errors that name the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import CamberError


def read_yaml(path: Path, shown: str) -> Any:
    """The data in a YAML file; `shown` names it in errors. Raises CamberError with one line:
    `no such file`, `cannot read: <reason>` or `not valid YAML at line N`."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CamberError("no such file", shown) from None
    except (OSError, UnicodeDecodeError) as err:
        raise CamberError(f"cannot read: {err.__class__.__name__}", shown) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise CamberError(f"not valid YAML{where}", shown) from None
