"""The top line: whether the daemon answers, the printer's state and port."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static

from ..model import StatusView

_STATE_STYLE = {
    "printing": "bold green", "paused": "bold yellow", "idle": "bold cyan",
    "error": "bold red", "disconnected": "bold red", "connecting": "yellow",
}


class StatusBar(Static):
    """One line: `daemon ● connected  printer idle  /dev/pts/3  camber 0.1.0`."""

    def __init__(self, url: str | None = None, **kwargs: object) -> None:
        super().__init__("", **kwargs)  # type: ignore[arg-type]
        self.url = url
        self.link_up = False
        self.link_note = "connecting…"
        self.status_view: StatusView | None = None

    def on_mount(self) -> None:
        """Draw the initial (not yet connected) line."""
        self._redraw()

    def set_link(self, up: bool, note: str = "") -> None:
        """Whether the daemon answers (`note` says why not, or what we are doing)."""
        self.link_up = up
        self.link_note = note
        self._redraw()

    def set_view(self, view: StatusView) -> None:
        """Show the printer part of a status answer."""
        self.status_view = view
        self._redraw()

    def _redraw(self) -> None:
        t = Text(no_wrap=True, overflow="ellipsis")
        t.append("daemon ", "dim")
        if self.link_up:
            t.append("● connected", "bold green")
        else:
            t.append("○ disconnected", "bold red")
            if self.link_note:
                t.append(f" ({self.link_note})", "red")
        v = self.status_view
        if v is not None and self.link_up:
            t.append("   printer ", "dim")
            t.append(v.printer_state, _STATE_STYLE.get(v.printer_state, "bold"))
        if self.url:
            t.append(f"   {self.url.removeprefix('http://')}", "dim")
        if v is not None and self.link_up and v.port:
            t.append(f"   {v.port}", "dim")
        self.update(t)
