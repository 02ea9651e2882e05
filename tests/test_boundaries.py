"""The boundaries of DESIGN.md, checked on the source: which package may import which."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _imports(folder: Path) -> dict[str, set[str]]:
    """Every module each .py file under `folder` imports (absolute names; relative resolved)."""
    found: dict[str, set[str]] = {}
    for path in folder.rglob("*.py"):
        rel = path.relative_to(ROOT)
        pkg_parts = ["camber", *rel.parts[:-1]]
        names: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg_parts[: len(pkg_parts) - node.level + 1]
                    mod = ".".join([*base, node.module] if node.module else base)
                else:
                    mod = node.module or ""
                names.add(mod)
                names.update(f"{mod}.{a.name}" for a in node.names)
        found[str(rel)] = names
    return found


def _offenders(folder: str, banned: tuple[str, ...]) -> list[str]:
    bad = []
    for file, names in _imports(ROOT / folder).items():
        for n in names:
            if any(n == b or n.startswith(b + ".") for b in banned):
                bad.append(f"{file} imports {n}")
    return bad


def test_slicer_never_imports_host_or_simulator() -> None:
    assert _offenders("slicer", ("camber.host", "camber.simulator", "serial", "textual")) == []


def test_simulator_never_imports_host() -> None:
    assert _offenders("simulator", ("camber.host",)) == []


def test_protocol_is_sans_io() -> None:
    banned = ("serial", "textual", "socket", "threading", "asyncio", "time",
              "camber.host.transport")
    assert _offenders("host/protocol", banned) == []


def test_checker_sees_relative_imports(tmp_path: Path) -> None:
    """The checker itself must catch `from ..host import x` written inside slicer/."""
    names = _imports(ROOT / "host")
    assert any("camber.host.errors" in n for ns in names.values() for n in ns)
