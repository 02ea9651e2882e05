"""Recent events and errors from the daemon, newest at the bottom."""

from __future__ import annotations

import time
from collections.abc import Callable

from rich.text import Text
from textual.events import Resize
from textual.widgets import RichLog

_KIND_STYLE = {"error": "bold red", "warn": "yellow", "job": "cyan", "state": "green",
               "console": "magenta", "ui": "dim"}


class EventLog(RichLog):
    """A scrolling log of events: `12:03:04 job  #3 part.stl: done`."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(max_lines=500, wrap=True, markup=False, min_width=10, **kwargs)  # type: ignore[arg-type]
        self.lines_added: list[str] = []
        self.clock: Callable[[float], time.struct_time] = time.localtime
        self.now: Callable[[], float] = time.time
        self._texts: list[Text] = []
        self._wrapped_at = 0

    def on_mount(self) -> None:
        """Titled border."""
        self.border_title = "Events"

    def add(self, kind: str, text: str, when: float | None = None) -> None:
        """Append one event (`when` as UNIX seconds; now when None)."""
        stamp = time.strftime("%H:%M:%S", self.clock(self.now() if when is None else when))
        line = Text()
        line.append(stamp + " ", "dim")
        line.append(f"{kind:<5.5} ", _KIND_STYLE.get(kind, "bold"))
        line.append(text, "red" if kind == "error" else "")
        self.lines_added.append(f"{stamp} {kind} {text}")
        del self.lines_added[:-500]
        self._texts.append(line)
        del self._texts[:-500]
        self.write(line)

    def on_resize(self, event: Resize) -> None:
        """Wrap every line again for a new width (RichLog wraps once, when written). The first
        sizing is RichLog's own (it writes the lines it deferred)."""
        if not self._size_known:
            self._wrapped_at = event.size.width
            return
        if self._texts and self.size.width != self._wrapped_at:
            self._wrapped_at = self.size.width
            self.clear()
            for line in self._texts:
                self.write(line)
