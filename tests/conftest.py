"""Shared fixtures. Tests pass without ../shared; `shared_models` skips optional checks only."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED_MODELS = ROOT.parent / "shared" / "models"


def run_camber(*args: str, timeout: float = 120, cwd: Path | None = None,
               input: str | None = None) -> subprocess.CompletedProcess[str]:
    """Run the real `camber` command (the installed console script's module) as a subprocess."""
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return subprocess.run(
        [sys.executable, "-m", "camber.host.cli", *args],
        capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env, input=input,
    )


@pytest.fixture
def camber():  # type: ignore[no-untyped-def]
    """The `run_camber` helper as a fixture."""
    return run_camber


@pytest.fixture
def shared_models() -> Path:
    """../shared/models when it is there (optional checks only)."""
    if not SHARED_MODELS.is_dir():
        pytest.skip("../shared/models is not present (optional check)")
    return SHARED_MODELS
