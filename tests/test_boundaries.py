"""The boundaries of DESIGN.md, checked on the source: which package may import which."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _imports(folder: Path, root: Path = ROOT) -> dict[str, set[str]]:
    """Every module each .py file under `folder` imports (absolute names; relative resolved
    against the file's package, `camber.<folders below root>`)."""
    found: dict[str, set[str]] = {}
    for path in folder.rglob("*.py"):
        rel = path.relative_to(root)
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


def test_dashboard_is_a_client() -> None:
    """host/tui talks to the daemon's API only: it never drives the printer link itself."""
    banned = ("camber.host.printer", "camber.host.streamer", "camber.host.daemon",
              "camber.host.transport", "camber.host.protocol", "camber.host.jobs",
              "camber.host.dobot_link", "serial")
    assert _offenders("host/tui", banned) == []


def test_checker_resolves_relative_imports(tmp_path: Path) -> None:
    """The checker must see `from ..host import x` written inside slicer/ as camber.host."""
    (tmp_path / "slicer" / "sub").mkdir(parents=True)
    (tmp_path / "slicer" / "sub" / "m.py").write_text(
        "from ...host import printer\nfrom ..errors import X\nimport serial.tools\n")
    names = _imports(tmp_path / "slicer", root=tmp_path)["slicer/sub/m.py"]
    assert "camber.host.printer" in names
    assert "camber.slicer.errors.X" in names
    assert "serial.tools" in names
