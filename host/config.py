"""The daemon's configuration: a YAML file (read with yaml.safe_load) validated with pydantic.

Every key has a default, so `camber serve --printer sim` works with no file at all. Command-line
flags override the file (see :func:`apply_overrides`). Relative paths in a config file are taken
relative to the file's folder; relative paths from flags or defaults relative to the current
folder. Errors are one line, e.g. `config.yaml: api.listen: expected HOST:PORT`.

Units: seconds, megabytes (upload limit), baud.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import CamberError
from .profiles import format_validation_error
from .yamlfile import read_yaml

DEFAULT_DATA = "camber-data"
DEFAULT_LISTEN = "127.0.0.1:8765"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def parse_listen(text: str) -> tuple[str, int]:
    """Split `HOST:PORT` (port 0 = any free port); raise ValueError when it is not that."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


class PrinterConfig(_Strict):
    """Which printer to drive: a serial port (device path or pyserial URL), or `sim` to start a
    simulated printer (`camber sim`) in the data folder."""

    port: str = "sim"
    baud: int | None = Field(None, gt=0)
    profile: str = "marlin-generic"
    # Only for port "sim": the simulator's time scale (0 = moves, heating and dwell take no
    # time), its link pacing (0 = unpaced) and its fault spec (see `camber sim --faults`).
    sim_time_scale: float = Field(0.0, ge=0)
    sim_baud: int = Field(0, ge=0)
    sim_faults: str | None = None
    connect_timeout_s: float = Field(15.0, gt=0)


class ApiConfig(_Strict):
    """The local HTTP API: where it listens, its key (generated and stored in the data folder
    when not given) and the largest upload accepted."""

    listen: str = DEFAULT_LISTEN
    key: str | None = Field(None, min_length=8)
    max_upload_mb: float = Field(64.0, gt=0)

    @field_validator("listen")
    @classmethod
    def _check_listen(cls, v: str) -> str:
        parse_listen(v)
        return v


class InboxConfig(_Strict):
    """The drop folder: where it is and how patient the watcher is (seconds)."""

    path: str | None = None  # default: <data>/inbox
    stable_s: float = Field(1.0, ge=0)  # a file's size and mtime unchanged this long = complete
    sidecar_wait_s: float = Field(2.0, ge=0)  # how long a model waits for its part.yaml
    orphan_sidecar_s: float = Field(30.0, ge=0)  # a part.yaml with no model fails after this
    poll_s: float = Field(0.5, gt=0)  # rescan interval (the fallback and a safety net)
    polling: bool = False  # force polling instead of file-system events


class JobsConfig(_Strict):
    """How jobs run."""

    require_confirmation: bool = False  # wait for POST /api/printer/start_next before each job
    # What SIGTERM does to a printing job: pause it (after whole lines), let it finish (a second
    # signal pauses), or cancel it (heaters off, head lifted).
    on_shutdown: Literal["pause", "finish", "cancel"] = "pause"
    slice_timeout_s: float = Field(900.0, gt=0)
    # Sliced G-code and uploads of jobs that ended longer ago are deleted (0 = keep for ever);
    # the jobs stay in the database. Files in the inbox's done/ and failed/ are never touched.
    keep_files_days: float = Field(30.0, ge=0)


class DaemonConfig(_Strict):
    """The whole `camber serve` configuration."""

    data: str = DEFAULT_DATA
    printer: PrinterConfig = PrinterConfig()
    api: ApiConfig = ApiConfig()
    inbox: InboxConfig = InboxConfig()
    jobs: JobsConfig = JobsConfig()
    log_level: Literal["debug", "info", "warning"] = "info"

    def data_dir(self) -> Path:
        """The data folder (absolute)."""
        return Path(self.data).expanduser().resolve()

    def inbox_dir(self) -> Path:
        """The inbox folder (absolute)."""
        if self.inbox.path:
            return Path(self.inbox.path).expanduser().resolve()
        return self.data_dir() / "inbox"


def _rebase(data: dict[str, Any], base: Path) -> None:
    """Make relative paths in a config file relative to the file's folder."""
    if isinstance(data.get("data"), str) and not Path(data["data"]).expanduser().is_absolute():
        data["data"] = str(base / data["data"])
    inbox = data.get("inbox")
    if (isinstance(inbox, dict) and isinstance(inbox.get("path"), str)
            and not Path(inbox["path"]).expanduser().is_absolute()):
        inbox["path"] = str(base / inbox["path"])


def parse(data: Any, shown: str, base: Path | None = None) -> DaemonConfig:
    """Validate loaded YAML data; `shown` names the source in errors, `base` rebases paths."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise CamberError("expected a mapping of keys at the top level", shown)
    if base is not None:
        _rebase(data, base)
    try:
        return DaemonConfig.model_validate(data)
    except ValidationError as err:
        raise CamberError(format_validation_error(err), shown) from None


def load(path: str | Path | None) -> DaemonConfig:
    """Read a config file (None = all defaults)."""
    if path is None:
        return DaemonConfig()
    p = Path(path).expanduser()
    shown = str(path)
    return parse(read_yaml(p, shown), shown, base=p.resolve().parent)


def apply_overrides(cfg: DaemonConfig, *, printer: str | None = None, baud: int | None = None,
                    profile: str | None = None, inbox: str | None = None,
                    data: str | None = None, api: str | None = None,
                    key: str | None = None) -> DaemonConfig:
    """Return a copy of `cfg` with the command-line flags that were given applied (validated)."""
    raw = cfg.model_dump()
    if printer is not None:
        raw["printer"]["port"] = printer
    if baud is not None:
        raw["printer"]["baud"] = baud
    if profile is not None:
        raw["printer"]["profile"] = profile
    if data is not None:
        raw["data"] = str(Path(data).expanduser().resolve())
    if inbox is not None:
        raw["inbox"]["path"] = str(Path(inbox).expanduser().resolve())
    if api is not None:
        raw["api"]["listen"] = api
    if key is not None:
        raw["api"]["key"] = key
    try:
        return DaemonConfig.model_validate(raw)
    except ValidationError as err:
        raise CamberError(format_validation_error(err), "command line") from None
