"""`camber sim`: build a firmware core from the settings and serve it on a pty until a signal."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any

from .errors import SimulatorInputError
from .faults import Faults, parse_faults
from .log import CommandLog
from .profile import SimProfile, load_profile
from .pty import PtyDevice, Server


@dataclass
class SimSettings:
    """Everything `camber sim` takes (units: baud in bits/s, latency in ms, reconnect in s)."""

    firmware: str = "marlin"  # "marlin" or "dobot"
    dobot_firmware: str = "stock"  # for firmware "dobot": "stock" (binary) or "marlin"
    link: str | None = None
    baud: int = 115200
    latency_ms: float = 0.0
    faults: str | None = None
    seed: int = 0
    log: str | None = None
    time_scale: float = 1.0
    profile: str | None = None
    advanced_ok: bool = False
    emergency_parser: bool = True
    rx_buffer: int = 128
    queue_depth: int = 32
    reconnect_after: float = 1.0
    reset_on_open: bool = True


def _check(settings: SimSettings) -> None:
    if settings.baud < 0:
        raise SimulatorInputError(f"{settings.baud}: must be 0 (unpaced) or more", "--baud")
    if settings.latency_ms < 0:
        raise SimulatorInputError(f"{settings.latency_ms}: must be >= 0", "--latency-ms")
    if settings.time_scale < 0:
        raise SimulatorInputError(f"{settings.time_scale}: must be >= 0", "--time-scale")
    if settings.rx_buffer < 16:
        raise SimulatorInputError(f"{settings.rx_buffer}: must be >= 16 bytes", "--rx-buffer")
    if settings.queue_depth < 1:
        raise SimulatorInputError(f"{settings.queue_depth}: must be >= 1", "--queue-depth")
    if settings.reconnect_after < 0:
        raise SimulatorInputError(f"{settings.reconnect_after}: must be >= 0",
                                  "--reconnect-after")


def _marlin_core(settings: SimSettings, prof: SimProfile, faults: Faults, log: CommandLog,
                 now: float) -> Any:
    from .marlin import MarlinConfig, MarlinCore

    reach = None
    home = (prof.workspace[0][0], prof.workspace[1][0], prof.workspace[2][0])
    machine, kinematics = "3D Printer", "Cartesian"
    if prof.kind == "arm" and prof.arm is not None:
        from .dobot_kinematics import reachable

        arm = prof.arm

        def reach(x: float, y: float, z: float) -> bool:
            return reachable(arm, x, y, z)

        home = (prof.bed_center[0], prof.bed_center[1], prof.workspace[2][1])
        machine, kinematics = "Dobot Magician", "Arm"
    cfg = MarlinConfig(
        time_scale=settings.time_scale, advanced_ok=settings.advanced_ok,
        emergency_parser=settings.emergency_parser, rx_buffer=settings.rx_buffer,
        workspace=prof.workspace, home=home, reach=reach, machine_type=machine,
        kinematics=kinematics,
    )
    return MarlinCore(cfg, faults, log.command, now)


def _dobot_core(settings: SimSettings, prof: SimProfile, faults: Faults, log: CommandLog,
                now: float) -> Any:
    from .dobot import DobotConfig, DobotCore

    if prof.arm is None:
        raise SimulatorInputError("the Dobot simulator needs a profile of kind arm",
                                  settings.profile)
    cfg = DobotConfig(time_scale=settings.time_scale, arm=prof.arm,
                      queue_depth=settings.queue_depth, workspace=prof.workspace)
    return DobotCore(cfg, faults, log.command, now)


def build(settings: SimSettings, now: float) -> tuple[Any, CommandLog, str]:
    """The core for the settings, its log and a one-word description of the firmware."""
    _check(settings)
    stock_dobot = settings.firmware == "dobot" and settings.dobot_firmware == "stock"
    if settings.firmware not in ("marlin", "dobot"):
        raise SimulatorInputError("firmware must be marlin or dobot", settings.firmware)
    default = ("dobot-magician-native" if stock_dobot else
               "dobot-magician" if settings.firmware == "dobot" else "marlin-generic")
    prof = load_profile(settings.profile or default)
    faults = Faults(parse_faults(settings.faults, "dobot" if stock_dobot else "marlin"),
                    settings.seed)
    log = CommandLog(settings.log)
    if stock_dobot:
        return _dobot_core(settings, prof, faults, log, now), log, "dobot"
    return _marlin_core(settings, prof, faults, log, now), log, "marlin"


def run(settings: SimSettings) -> int:
    """Serve until SIGINT/SIGTERM; print the device path first and a JSON summary last."""
    start = time.monotonic()
    core, log, kind = build(settings, start)
    device = PtyDevice(settings.link)
    print(device.path, flush=True)
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)

    def _stop(_signum: int, _frame: Any) -> None:
        with contextlib.suppress(OSError):
            os.write(write_fd, b"x")

    old = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    server = Server(core, device, baud=settings.baud, latency_s=settings.latency_ms / 1000.0,
                    reconnect_after_s=settings.reconnect_after,
                    reset_on_open=settings.reset_on_open,
                    on_event=lambda msg: print(f"sim: {msg}", file=sys.stderr, flush=True))
    try:
        server.serve(read_fd)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        device.close()
        os.close(read_fd)
        os.close(write_fd)
        summary: dict[str, Any] = {"firmware": kind, **core.summary(),
                                   "logged": log.count,
                                   "bytes_in": server.bytes_in, "bytes_out": server.bytes_out,
                                   "dropped_out_bytes": server.dropped_out,
                                   "opens": server.opens, "disconnects": server.disconnects,
                                   "elapsed_s": round(time.monotonic() - start, 3),
                                   "settings": {"baud": settings.baud,
                                                "latency_ms": settings.latency_ms,
                                                "time_scale": settings.time_scale,
                                                "faults": core.faults.spec.to_dict(),
                                                "seed": settings.seed}}
        log.summary(summary)
        print(json.dumps({"summary": summary}), flush=True)
    return 0
