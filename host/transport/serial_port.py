"""A serial port (a device path or a pyserial URL such as `socket://host:port` or
`rfc2217://host:port`) with a reader thread that hands received bytes to a callback, and clean
detection of a port that vanished (USB unplugged, pty closed).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable

import serial

log = logging.getLogger(__name__)


class PortError(Exception):
    """The port cannot be opened or is gone; the message says why."""


class SerialTransport:
    """Open with :meth:`open`; bytes arrive at `on_data(data)` on the reader thread; when the
    port fails, or `on_data` raises (logged), the port is closed, `on_lost(reason)` is called
    once (on the reader thread) and the reader stops."""

    def __init__(self, url: str, baud: int, on_data: Callable[[bytes], None],
                 on_lost: Callable[[str], None]) -> None:
        self.url = url
        self.baud = baud
        self._on_data = on_data
        self._on_lost = on_lost
        self._ser: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._closing = False
        self._write_lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        """Whether the port is open and its reader running."""
        return self._ser is not None and not self._closing

    def open(self) -> None:
        """Open the port and start the reader; PortError if it cannot be opened."""
        self._closing = False
        try:
            ser: serial.Serial = serial.serial_for_url(
                self.url, baudrate=self.baud, timeout=0.2, write_timeout=5.0, do_not_open=True)
            ser.dsrdtr = False
            ser.rtscts = False
            ser.open()
        except (serial.SerialException, OSError, ValueError) as err:
            raise PortError(f"cannot open {self.url}: {_why(err)}") from None
        self._ser = ser
        self._thread = threading.Thread(target=self._read_loop, name=f"serial-rx {self.url}",
                                        daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:
        """Write bytes; PortError if the port is gone."""
        ser = self._ser
        if ser is None:
            raise PortError("port is closed")
        try:
            with self._write_lock:
                ser.write(data)
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            raise PortError(f"write failed: {_why(err)}") from None

    def close(self) -> None:
        """Close the port and stop the reader (no on_lost call)."""
        self._closing = True
        ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(Exception):
                ser.cancel_read()
            with contextlib.suppress(Exception):
                ser.close()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)
        self._thread = None

    def _read_loop(self) -> None:
        ser = self._ser
        assert ser is not None
        reason = ""
        while not self._closing:
            try:
                data = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                reason = _why(err)
                break
            if data:
                try:
                    self._on_data(data)
                except Exception as err:  # a bug while handling data: report the port lost
                    log.exception("serial %s: error while handling received data", self.url)
                    reason = f"internal error handling received data: {_why(err)}"
                    break
        if not self._closing:
            self._ser = None
            with contextlib.suppress(Exception):
                ser.close()
            self._on_lost(reason or "port closed")


def _why(err: BaseException) -> str:
    text = str(err) or err.__class__.__name__
    if "readiness to read but returned no data" in text:
        return "device disconnected"
    return text.splitlines()[0]
