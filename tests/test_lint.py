"""ruff and mypy over the whole source, as part of the test command."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"host": "host", "slicer": "slicer", "simulator": "simulator",
            "firmware_profiles": "firmware_profiles"}


def _tool(name: str) -> str:
    found = Path(sys.executable).parent / name
    return str(found) if found.exists() else (shutil.which(name) or name)


def test_ruff_clean() -> None:
    r = subprocess.run([_tool("ruff"), "check", "--no-cache", "."], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_mypy_clean(tmp_path: Path) -> None:
    # mypy cannot see setuptools' package-dir mapping through an editable install, so give it a
    # link tree that maps camber.<name> to the source folders.
    root = tmp_path / "camber"
    root.mkdir()
    for name, folder in PACKAGES.items():
        (root / name).symlink_to(ROOT / folder, target_is_directory=True)
    r = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
         "--cache-dir", str(tmp_path / ".mypy_cache"),
         "-p", "camber.host", "-p", "camber.slicer", "-p", "camber.simulator"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
