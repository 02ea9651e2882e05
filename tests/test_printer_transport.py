"""The serial transport under the printer, against `camber sim marlin` over a real pty
(tests/simproc.py)."""

from __future__ import annotations

import threading

from simproc import sim_factory  # noqa: F401  (fixture)

from camber.host.transport.serial_port import SerialTransport


def test_error_in_on_data_reports_the_port_lost(sim_factory) -> None:  # noqa: F811
    """A bug in the data handler must not kill the reader silently: the port is reported lost
    (so the printer fails the job and reopens the port)."""
    sim = sim_factory("marlin")
    lost: list[str] = []
    got_lost = threading.Event()

    def on_data(data: bytes) -> None:
        raise ValueError("handler bug")

    def on_lost(reason: str) -> None:
        lost.append(reason)
        got_lost.set()

    t = SerialTransport(sim.port, 115200, on_data, on_lost)
    t.open()
    try:
        t.write(b"M105\n")
        assert got_lost.wait(5), "the reader died without reporting the port lost"
    finally:
        t.close()
    assert lost == [lost[0]] and "handler bug" in lost[0] and not t.is_open
