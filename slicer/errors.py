"""Errors raised by the slicer for input it cannot use (the host shows them as one line)."""

from __future__ import annotations


class SlicerInputError(ValueError):
    """A mesh, surface spec or setting the slicer cannot use.

    `path` names the offending file when there is one; `problem` says what is wrong.
    """

    def __init__(self, problem: str, path: str | None = None) -> None:
        self.problem = problem
        self.path = path
        super().__init__(f"{path}: {problem}" if path else problem)
