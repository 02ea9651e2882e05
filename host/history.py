"""The lines already sent, by number, for resend requests (a bounded ring)."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Sent:
    """A numbered line as sent: its command, the job command index it carries (None for host
    commands) and whether it was typed on the console."""

    command: str
    job_index: int | None
    console: bool = False


class History:
    """The last `size` numbered lines. `size` must exceed the most lines the window can hold
    (RX buffer / shortest line) plus what is sent while a resend is being settled."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._lines: OrderedDict[int, Sent] = OrderedDict()

    def add(self, n: int, sent: Sent) -> None:
        """Remember line n (replacing an older line n after a renumbering)."""
        self._lines.pop(n, None)
        self._lines[n] = sent
        while len(self._lines) > self.size:
            self._lines.popitem(last=False)

    def get(self, n: int) -> Sent | None:
        """Line n, or None if it is no longer (or never was) in the history."""
        return self._lines.get(n)

    def clear(self) -> None:
        """Forget everything (after M110 renumbering)."""
        self._lines.clear()
