"""The job queue: a table of jobs with keys to move one earlier or later and to cancel it."""

from __future__ import annotations

from typing import Any, ClassVar

from textual.binding import Binding, BindingType
from textual.message import Message
from textual.widgets import DataTable

from ..model import QueueRow


class QueueTable(DataTable[str]):
    """Queued jobs (id, name, state). `+`/`-` move the selected job, `x` cancels it."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("plus", "move(-1)", "Earlier", show=False),
        Binding("minus", "move(1)", "Later", show=False),
        Binding("x", "cancel_job", "Cancel job", show=False),
    ]

    class MoveJob(Message):
        """Ask to move job `job_id` to `position` in the queue."""

        def __init__(self, job_id: Any, position: int) -> None:
            super().__init__()
            self.job_id = job_id
            self.position = position

    class CancelJob(Message):
        """Ask to cancel queued job `job_id`."""

        def __init__(self, job_id: Any) -> None:
            super().__init__()
            self.job_id = job_id

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(cursor_type="row", zebra_stripes=True, **kwargs)
        self.rows_shown: tuple[QueueRow, ...] = ()

    def on_mount(self) -> None:
        """Columns and a titled border."""
        self.add_column("id", key="id", width=4)
        self.add_column("job", key="job")
        self.add_column("state", key="state", width=10)
        self.border_title = "Queue"

    def show(self, rows: tuple[QueueRow, ...]) -> None:
        """Show `rows` (redrawn only when they changed; keeps the selected job selected)."""
        if rows == self.rows_shown:
            return
        selected = self.selected_job()
        self.rows_shown = rows
        self.clear()
        for r in rows:
            state = r.state if not r.reason else f"{r.state}: {r.reason}"
            self.add_row(str(r.id), r.name, state, key=str(r.id))
        if not rows:
            self.border_subtitle = "empty"
            return
        self.border_subtitle = f"{len(rows)} queued · +/- move · x cancel"
        for i, r in enumerate(rows):
            if selected is not None and r.id == selected:
                self.move_cursor(row=i)

    def selected_job(self) -> Any:
        """The id of the job under the cursor (None when the table is empty)."""
        if not self.rows_shown or self.cursor_row < 0 or self.cursor_row >= len(self.rows_shown):
            return None
        return self.rows_shown[self.cursor_row].id

    def action_move(self, delta: int) -> None:
        """Move the selected job `delta` places (negative: earlier)."""
        job = self.selected_job()
        if job is None:
            return
        pos = max(0, min(len(self.rows_shown) - 1, self.cursor_row + delta))
        if pos != self.cursor_row:
            self.post_message(self.MoveJob(job, pos))

    def action_cancel_job(self) -> None:
        """Cancel the selected job."""
        job = self.selected_job()
        if job is not None:
            self.post_message(self.CancelJob(job))
