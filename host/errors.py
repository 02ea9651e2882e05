"""Errors the user can act on. The CLI prints them as one line and exits with `exit_code`."""

from __future__ import annotations

from pathlib import Path


class CamberError(Exception):
    """Bad input or a refused request: one line naming the file (if any) and the problem."""

    exit_code = 2

    def __init__(self, problem: str, path: str | Path | None = None) -> None:
        self.problem = problem
        self.path = None if path is None else str(path)
        super().__init__(self.line())

    def line(self) -> str:
        """The one-line message shown to the user."""
        return f"{self.path}: {self.problem}" if self.path else self.problem


class NotPrintable(CamberError):
    """The toolpath collides with the head or leaves the machine's reach (exit 3)."""

    exit_code = 3


class RunFailed(CamberError):
    """A run that started but did not finish: a print that failed, a lost link (exit 1)."""

    exit_code = 1
