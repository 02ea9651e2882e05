"""The simulator's JSON-lines log: one record per executed command, then a summary record."""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

from .errors import SimulatorInputError


class CommandLog:
    """Writes `{"i", "cmd", "t", "pos", "e", ...}` records, flushed as written (or nowhere)."""

    def __init__(self, path: str | Path | None) -> None:
        self.path = None if path is None else Path(path)
        self.count = 0
        self._file: IO[str] | None = None
        if self.path is not None:
            try:
                self._file = self.path.open("w", encoding="utf-8")
            except OSError as err:
                raise SimulatorInputError(
                    f"cannot write the log: {err.strerror}", str(self.path)) from None

    def command(self, record: dict[str, Any]) -> None:
        """Append one executed-command record; `i` (1-based sequence) is set here."""
        self.count += 1
        record = {"i": self.count, **record}
        if self._file is not None:
            self._file.write(json.dumps(record, separators=(", ", ": ")) + "\n")
            self._file.flush()

    def summary(self, data: dict[str, Any]) -> None:
        """Write the last record `{"summary": data}` and close the file."""
        if self._file is not None:
            self._file.write(json.dumps({"summary": data}) + "\n")
            self._file.close()
            self._file = None
