"""The G-code console: type a line, it goes to the printer; replies come back as events."""

from __future__ import annotations

from typing import ClassVar

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Vertical
from textual.message import Message
from textual.screen import ModalScreen
from textual.widgets import Footer, Input, RichLog, Static


class ConsoleScreen(ModalScreen[None]):
    """A log of what was sent and replied, and an input line. Escape closes it."""

    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "close", "Close console")]

    class Send(Message):
        """Ask the app to send `line` to the printer."""

        def __init__(self, line: str) -> None:
            super().__init__()
            self.line = line

    def __init__(self, history: list[tuple[str, str]] | None = None) -> None:
        super().__init__()
        self.history = list(history or [])
        self.lines: list[str] = []

    def compose(self) -> ComposeResult:
        """Title, log, input."""
        with Vertical(id="console-box"):
            yield Static("G-code console — Enter sends, Esc closes", id="console-title")
            yield RichLog(id="console-log", wrap=True, markup=False, max_lines=1000)
            yield Input(placeholder="G-code, e.g. M105", id="console-input")
        yield Footer()

    def on_mount(self) -> None:
        """Replay what the app kept, focus the input."""
        for direction, text in self.history:
            self.add(direction, text)
        self.query_one("#console-input", Input).focus()

    def add(self, direction: str, text: str) -> None:
        """Add one line: direction ">" sent, "<" received, "!" an error."""
        style = {">": "bold cyan", "<": "", "!": "bold red"}.get(direction, "")
        self.lines.append(f"{direction} {text}")
        self.query_one("#console-log", RichLog).write(Text(f"{direction} {text}", style=style))

    @on(Input.Submitted, "#console-input")
    def _submitted(self, event: Input.Submitted) -> None:
        line = event.value.strip()
        event.input.value = ""
        if line:
            self.post_message(self.Send(line))

    def action_close(self) -> None:
        """Close the console (the printer carries on)."""
        self.dismiss(None)
