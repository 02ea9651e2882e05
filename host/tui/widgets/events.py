"""Recent events and errors from the daemon, newest at the bottom."""

from __future__ import annotations

import time
from collections.abc import Callable

from rich.text import Text
from textual.widgets import RichLog

_KIND_STYLE = {"error": "bold red", "warning": "yellow", "job": "cyan", "state": "green",
               "console": "magenta", "ui": "dim"}


class EventLog(RichLog):
    """A scrolling log of events: `12:03:04 job  #3 part.stl: done`."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(max_lines=500, wrap=False, markup=False, min_width=10, **kwargs)  # type: ignore[arg-type]
        self.lines_added: list[str] = []
        self.clock: Callable[[float], time.struct_time] = time.localtime
        self.now: Callable[[], float] = time.time

    def on_mount(self) -> None:
        """Titled border."""
        self.border_title = "Events"

    def add(self, kind: str, text: str, when: float | None = None) -> None:
        """Append one event (`when` as UNIX seconds; now when None)."""
        stamp = time.strftime("%H:%M:%S", self.clock(self.now() if when is None else when))
        line = Text(no_wrap=True, overflow="ellipsis")
        line.append(stamp + " ", "dim")
        line.append(f"{kind:<7.7} ", _KIND_STYLE.get(kind, "bold"))
        line.append(text, "red" if kind == "error" else "")
        self.lines_added.append(f"{stamp} {kind} {text}")
        del self.lines_added[:-500]
        self.write(line)
