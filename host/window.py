"""What the host has sent and the firmware has not yet acknowledged (sans-I/O).

Lines in flight are counted in bytes against the firmware's RX buffer, so sending ahead never
overflows it. Acknowledgements are matched conservatively: a plain `ok` retires the oldest entry;
an `ok N<n>` (ADVANCED_OK) retires everything up to line n; an `ok T:` (the answer to an
unnumbered M105, a *probe*) retires everything up to the oldest probe. A lost ok therefore leaves
an entry that looks unacknowledged (never the reverse): the window only ever under-estimates its
free space, and the next probe's answer clears such leftovers.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(slots=True)
class Entry:
    """One line on its way: `n` its number (None for an unnumbered probe), `nbytes` with the line
    ending, `sent_at` in seconds (caller's clock), `code` the command word (G1, M109...),
    `job_index` the job command it carries (None for host commands), `console` if typed by hand,
    `duration_s` the host's estimate of its execution time."""

    n: int | None
    nbytes: int
    sent_at: float
    code: str
    job_index: int | None = None
    console: bool = False
    duration_s: float = 0.0
    after_resync: bool = False

    @property
    def probe(self) -> bool:
        """An M105 (numbered or not): its `ok T:` marks a point in the stream."""
        return self.code == "M105"


class Window:
    """The FIFO of entries in flight and their byte count; `capacity` in bytes."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.entries: deque[Entry] = deque()
        self.nbytes = 0
        self._probes = 0             # M105 entries among them (kept, not counted per call)

    def __len__(self) -> int:
        return len(self.entries)

    def fits(self, nbytes: int) -> bool:
        """Whether `nbytes` more fit into the firmware's RX buffer now."""
        return self.nbytes + nbytes <= self.capacity

    def push(self, entry: Entry) -> None:
        """Record a line just written."""
        self.entries.append(entry)
        self.nbytes += entry.nbytes
        self._probes += entry.probe

    def oldest(self) -> Entry | None:
        """The entry waiting longest, or None."""
        return self.entries[0] if self.entries else None

    def probes(self) -> int:
        """How many M105 probes are in flight."""
        return self._probes

    def _pop(self) -> Entry:
        e = self.entries.popleft()
        self.nbytes -= e.nbytes
        self._probes -= e.probe
        return e

    def ack_plain(self) -> list[Entry]:
        """A plain `ok`: retire the oldest entry (none if empty)."""
        return [self._pop()] if self.entries else []

    def ack_number(self, n: int) -> list[Entry]:
        """`ok N<n>`: retire every entry up to and including line n (plain ok if n is unknown)."""
        if not any(e.n == n for e in self.entries):
            return self.ack_plain()
        out = []
        while self.entries:
            e = self._pop()
            out.append(e)
            if e.n == n:
                break
        return out

    def ack_probe(self) -> list[Entry]:
        """`ok T:`: retire every entry up to and including the oldest probe (plain ok if none)."""
        if not any(e.probe for e in self.entries):
            return self.ack_plain()
        out = []
        while self.entries:
            e = self._pop()
            out.append(e)
            if e.probe:
                break
        return out

    def settle_before(self, entry: Entry) -> list[Entry]:
        """Retire every entry older than `entry` (an answered probe); `entry` stays."""
        out = []
        while self.entries and self.entries[0] is not entry:
            out.append(self._pop())
        return out

    def remove(self, entry: Entry) -> None:
        """Forget one entry (a probe given up as lost)."""
        self.entries.remove(entry)
        self.nbytes -= entry.nbytes
        self._probes -= entry.probe

    def drop_from(self, n: int) -> list[Entry]:
        """Forget numbered entries n and later (the firmware refused or flushed them); probes
        sent behind them stay (they are unnumbered and may still be answered)."""
        kept: deque[Entry] = deque()
        dropped = []
        for e in self.entries:
            if e.n is not None and e.n >= n:
                dropped.append(e)
            else:
                kept.append(e)
        self.entries = kept
        self.nbytes = sum(e.nbytes for e in kept)
        self._probes = sum(e.probe for e in kept)
        return dropped

    def clear(self) -> list[Entry]:
        """Forget everything in flight."""
        out = list(self.entries)
        self.entries.clear()
        self.nbytes = 0
        self._probes = 0
        return out
