"""The pseudo-terminal around a firmware core: open, publish, pace, serve.

One thread runs a select loop: it reads what the host writes to the pty, hands it to the core
as it would arrive at `baud` (8N1: 10 bits a byte), lets the core's clock run, and writes the
core's output back paced at the baud rate, each line `latency_s` late (a USB-serial latency
timer). `baud` 0 turns pacing off. While no program has the device open the output is dropped;
when one opens it the board resets (DTR on an Arduino-class board) and prints its banner.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import time
import tty
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from .errors import SimulatorInputError

POLL_S = 0.02  # how often a closed device is checked for a new opener (s)
BOOT_DELAY_S = 0.05  # between the open and the banner (pyserial flushes input on open) (s)
MAX_PENDING_LINES = 20000  # output kept for a program that does not read


class Core(Protocol):
    """What the pty loop needs of a firmware core (MarlinCore, DobotCore)."""

    request: str | None

    def boot(self, now: float) -> None: ...
    def receive(self, data: bytes, now: float) -> None: ...
    def step(self, now: float) -> None: ...
    def take_output(self) -> bytes: ...
    def next_deadline(self) -> float | None: ...


class PtyDevice:
    """A pty master in raw mode, its slave path, and an optional stable symlink to it."""

    def __init__(self, link: str | Path | None = None) -> None:
        self.link = None if link is None else Path(link)
        if self.link is not None:
            if self.link.exists() and not self.link.is_symlink():
                raise SimulatorInputError("exists and is not a symlink", str(self.link))
            if not self.link.parent.is_dir():
                raise SimulatorInputError("its folder does not exist", str(self.link))
        self.master = -1
        self.path = ""
        self.open()

    def open(self) -> None:
        """Create the pty (raw mode, non-blocking master) and point the symlink at it."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)  # reads on the master now fail with EIO until a program opens it
        os.set_blocking(master, False)
        self.master = master
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            try:
                tmp.symlink_to(self.path)
                os.replace(tmp, self.link)
            except OSError as err:
                raise SimulatorInputError(
                    f"cannot create the symlink: {err.strerror}", str(self.link)) from None

    def close(self) -> None:
        """Close the master (the host sees the device vanish) and remove the symlink."""
        if self.master >= 0:
            os.close(self.master)
            self.master = -1
        if self.link is not None and self.link.is_symlink():
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()


class Server:
    """Serves one core on a PtyDevice until `stop_fd` becomes readable.

    baud: bits/s for pacing both directions (0 = unpaced); latency_s: added to every line the
    firmware sends (s); reconnect_after_s: how long the port stays away after a disconnect
    fault (s); reset_on_open: the board reboots when a program opens the port.
    """

    def __init__(self, core: Core, device: PtyDevice, baud: int = 115200,
                 latency_s: float = 0.0, reconnect_after_s: float = 1.0,
                 reset_on_open: bool = True,
                 on_event: Callable[[str], None] | None = None) -> None:
        self.core = core
        self.dev = device
        self.byte_s = 10.0 / baud if baud > 0 else 0.0
        self.latency_s = latency_s
        self.reconnect_after_s = reconnect_after_s
        self.reset_on_open = reset_on_open
        self.on_event = on_event or (lambda _msg: None)
        self.connected = False
        self.opens = 0
        self.disconnects = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self.dropped_out = 0
        self._in: deque[bytes] = deque()  # read from the host, not yet delivered
        self._in_clock = 0.0  # when the last delivered input byte finished arriving
        self._out: deque[tuple[float, bytes]] = deque()  # (eligible time, line)
        self._out_clock = 0.0  # when the wire is free for the next output byte
        self._boot_at: float | None = None
        self._next_poll = 0.0
        self._reopen_at: float | None = None
        self._force_boot = False

    # -------------------------------------------------------------- the loop
    def serve(self, stop_fd: int) -> None:
        """Run until `stop_fd` is readable (a signal handler writes to it)."""
        while True:
            now = time.monotonic()
            self._tick(now)
            timeout = self._timeout(time.monotonic())
            rlist = [stop_fd]
            if self.dev.master >= 0 and self.connected:
                rlist.append(self.dev.master)
            wlist = [self.dev.master] if (self.dev.master >= 0 and self._write_due(now)) else []
            try:
                readable, _writable, _ = select.select(rlist, wlist, [], timeout)
            except InterruptedError:
                continue
            if stop_fd in readable:
                return
            now = time.monotonic()
            if self.dev.master in readable:
                self._read(now)

    def _timeout(self, now: float) -> float:
        times = [now + 0.5]
        deadline = self.core.next_deadline()
        if deadline is not None:
            times.append(deadline)
        if self._in:
            times.append(self._in_clock + max(self.byte_s, 0.001))
        if self._out and self._next_write_time() > now:
            times.append(self._next_write_time())  # when due, select waits for writability
        if not self.connected:
            times.append(self._next_poll)
        if self._boot_at is not None:
            times.append(self._boot_at)
        if self._reopen_at is not None:
            times.append(self._reopen_at)
        return max(0.0, min(times) - now)

    def _tick(self, now: float) -> None:
        if self.dev.master < 0:
            if self._reopen_at is not None and now >= self._reopen_at:
                self._reopen_at = None
                self.dev.open()
                self.on_event(f"reconnected {self.dev.path}")
                self._next_poll = now
            else:
                self.core.step(now)
                self.core.take_output()
                return
        if not self.connected and now >= self._next_poll:
            self._poll_open(now)
        if self._boot_at is not None and now >= self._boot_at:
            self._boot_at = None
            self.core.boot(now)
        self._deliver(now)
        self.core.step(now)
        if self.core.request == "disconnect":
            self.core.request = None
            self._disconnect(now)
            return
        self._collect(now)
        self._write(now)

    # --------------------------------------------------------------- input
    def _poll_open(self, now: float) -> None:
        """With no program on the device a master read fails with EIO; EAGAIN means opened."""
        self._next_poll = now + POLL_S
        try:
            data = os.read(self.dev.master, 4096)
        except BlockingIOError:
            data = b""
        except OSError as err:
            if err.errno == errno.EIO:
                return
            raise
        self._opened(now)
        if data:
            self._in.append(data)

    def _opened(self, now: float) -> None:
        self.connected = True
        self.opens += 1
        self._in.clear()
        self._out.clear()
        self._out_clock = self._in_clock = now
        self.on_event(f"opened {self.dev.path}")
        if self.reset_on_open or self.opens == 1 or self._force_boot:
            self._force_boot = False
            self._boot_at = now + BOOT_DELAY_S

    def _read(self, now: float) -> None:
        try:
            data = os.read(self.dev.master, 65536)
        except BlockingIOError:
            return
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            data = b""
        if not data:  # the program closed the device
            self.connected = False
            self._in.clear()
            self._out.clear()
            self._next_poll = now + POLL_S
            self.on_event("closed")
            return
        self.bytes_in += len(data)
        if self._boot_at is not None:
            return  # bytes sent while the board boots are lost, as on a real board
        if not self._in:
            self._in_clock = max(self._in_clock, now)
        self._in.append(data)

    def _deliver(self, now: float) -> None:
        """Hand the core every input byte that has arrived by `now` at the baud rate."""
        while self._in:
            chunk = self._in[0]
            if self.byte_s <= 0:
                self._in.popleft()
                self.core.receive(chunk, now)
                continue
            due = int((now - self._in_clock) / self.byte_s)
            if due <= 0:
                return
            part = chunk[:due]
            if len(part) == len(chunk):
                self._in.popleft()
            else:
                self._in[0] = chunk[len(part):]
            self._in_clock += len(part) * self.byte_s
            self.core.receive(part, now)

    # -------------------------------------------------------------- output
    def _collect(self, now: float) -> None:
        data = self.core.take_output()
        if not data or not self.connected:
            return
        if len(self._out) > MAX_PENDING_LINES:  # the program is not reading: drop, as USB does
            self.dropped_out += len(data)
            return
        ready = now + self.latency_s
        start = 0
        while start < len(data):
            end = data.find(b"\n", start)
            end = len(data) if end < 0 else end + 1
            self._out.append((ready, data[start:end]))
            start = end

    def _next_write_time(self) -> float:
        ready, line = self._out[0]
        return max(ready, self._out_clock) + len(line) * self.byte_s

    def _write_due(self, now: float) -> bool:
        return bool(self._out) and self._next_write_time() <= now

    def _write(self, now: float) -> None:
        """Write every line whose last byte is due by `now` (a paced line arrives whole)."""
        if self.byte_s <= 0:
            batch = bytearray()
            while self._out and self._out[0][0] <= now:
                batch += self._out.popleft()[1]
            if batch:
                self._send(bytes(batch))
            return
        while self._out and self._next_write_time() <= now:
            finish = self._next_write_time()
            _, line = self._out.popleft()
            self._out_clock = finish
            if not self._send(line):
                return

    def _send(self, data: bytes) -> bool:
        try:
            written = os.write(self.dev.master, data)
        except BlockingIOError:
            written = 0
        except OSError as err:
            if err.errno == errno.EIO:  # the program went away
                self.connected = False
                self._out.clear()
                return False
            raise
        self.bytes_out += written
        if written < len(data):  # the host is not reading: keep the rest for later
            self._out.appendleft((0.0, data[written:]))
            return False
        return True

    # ---------------------------------------------------------- disconnect
    def _disconnect(self, now: float) -> None:
        """The port vanishes, then comes back as a freshly booted board."""
        self.disconnects += 1
        self.on_event("disconnect")
        self.dev.close()
        self.connected = False
        self._in.clear()
        self._out.clear()
        self.core.take_output()
        self._reopen_at = now + self.reconnect_after_s
        self._force_boot = True
