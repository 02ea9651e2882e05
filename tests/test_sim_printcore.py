"""A real third-party host: Printrun's printcore streams 5,000 lines to `camber sim marlin`."""

from __future__ import annotations

import time

from simproc import sim_factory

__all__ = ["sim_factory"]


def test_printcore_streams_5000_lines_once_in_order(sim_factory) -> None:  # type: ignore[no-untyped-def]
    from printrun import gcoder
    from printrun.printcore import printcore

    lines = ["G28", "G90", "M83"]
    lines += [f"G1 X{10 + (k % 180) * 0.5:.2f} Y{10 + (k // 180) * 0.4:.2f} E0.0{k % 10}"
              f" F3000 ; move {k}" for k in range(4994)]
    lines += ["M84", "M105", ""]
    assert len(lines) == 5000
    sim = sim_factory("marlin")
    p = printcore(sim.port, 115200)
    try:
        deadline = time.monotonic() + 20
        while not p.online and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.online, "printcore did not see the printer"
        before = len(sim.commands())
        assert p.startprint(gcoder.LightGCode(lines))
        deadline = time.monotonic() + 60
        while p.printing and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not p.printing, "printcore did not finish in 60 s"
    finally:
        p.disconnect()
    summary = sim.stop()
    cmds = sim.commands()[before:]
    # printcore sends M110 N-1 before the job and again after it; the rest is the job,
    # comments stripped, every line once, in order.
    expected = [x.split(";")[0].strip() for x in lines if x.split(";")[0].strip()]
    job = [c for c in cmds if c != "M110 N-1" and c != "M105"]
    assert job == [c for c in expected if c != "M105"]
    assert cmds.count("M110 N-1") >= 1
    assert sum(summary["errors"].values()) == 0
