"""The current job: name, layer k of n, a progress bar, elapsed and time left, filament used."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import ProgressBar, Static

from ..model import JobView, fmt_duration


class JobPanel(Vertical):
    """Shows the job the printer is on, or "no job"."""

    def compose(self) -> ComposeResult:
        """Name, layer, bar, times, filament."""
        yield Static("no job", id="job-name")
        yield Static("", id="job-layer")
        yield ProgressBar(total=100, show_eta=False, id="job-bar")
        yield Static("", id="job-times")
        yield Static("", id="job-filament")

    def on_mount(self) -> None:
        """Titled border."""
        self.border_title = "Job"

    def show(self, job: JobView | None) -> None:
        """Show `job` (None: no current job)."""
        name = self.query_one("#job-name", Static)
        layer = self.query_one("#job-layer", Static)
        bar = self.query_one("#job-bar", ProgressBar)
        times = self.query_one("#job-times", Static)
        filament = self.query_one("#job-filament", Static)
        if job is None:
            name.update("no job")
            for w in (layer, times, filament):
                w.update("")
            bar.update(total=100, progress=0)
            return
        ident = "" if job.id is None else f"#{job.id} "
        state = f" ({job.state})" if job.state else ""
        name.update(f"{ident}{job.name}{state}")
        if job.layer is not None and job.layer_count:
            layer.update(f"layer {job.layer + 1} of {job.layer_count}")
        elif job.layer is not None:
            layer.update(f"layer {job.layer + 1}")
        else:
            layer.update("layer -")
        bar.update(total=100, progress=round((job.progress or 0.0) * 100, 1))
        elapsed, left = fmt_duration(job.elapsed_s), fmt_duration(job.remaining_s)
        times.update(f"elapsed {elapsed}   left {left}")
        fil = "-" if job.filament_mm is None else f"{job.filament_mm / 1000:.2f} m"
        filament.update(f"filament {fil}")
