"""Errors raised by the simulator for settings it cannot use (shown as one line)."""

from __future__ import annotations


class SimulatorInputError(ValueError):
    """A bad simulator setting (fault spec, link path, profile). `problem` says what is wrong."""

    def __init__(self, problem: str, path: str | None = None) -> None:
        self.problem = problem
        self.path = path
        super().__init__(f"{path}: {problem}" if path else problem)
