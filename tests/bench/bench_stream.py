"""Streaming benchmark: camber's printer link vs the link's raw capacity and vs Printrun's
printcore, on the same simulator (`camber sim marlin`, moves instant so the link is the limit).

    .venv/bin/python tests/bench/bench_stream.py [--lines 6000] [--repeat 1]

For each link (115200 baud with 2 ms latency, 250000 baud with 2 ms latency) it prints lines/s,
the raw capacity (bytes/s of 8N1 divided by the mean numbered line length as camber sends it,
ok traffic ignored), the ratio, and the host CPU seconds per 10,000 lines (user + system of this
process, which runs only the host under test; the simulator is a subprocess).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from simproc import SimProc  # noqa: E402
from stream_jobs import write_job  # noqa: E402

from camber.host import profiles  # noqa: E402
from camber.host.printer import Printer  # noqa: E402
from camber.host.protocol.marlin import encode_numbered  # noqa: E402


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_camber(port: str, gcode: Path) -> tuple[float, float, int]:
    """(seconds, cpu seconds, lines) for one job."""
    p = Printer(port, profiles.load("marlin-generic"), reconnect=False)
    p.connect(timeout=10)
    try:
        c0, t0 = _cpu(), time.monotonic()
        p.start_job(gcode, gcode.name)
        out = p.wait_job(600)
        dt, cpu = time.monotonic() - t0, _cpu() - c0
    finally:
        p.disconnect()
    if out.state != "done":
        raise SystemExit(f"camber job {out.state}: {out.reason}")
    return dt, cpu, int(out.stats["lines"])


def run_printcore(port: str, baud: int, lines: list[str]) -> tuple[float, float, int]:
    """(seconds, cpu seconds, lines) for printcore streaming the same commands."""
    from printrun import gcoder
    from printrun.printcore import printcore

    pc = printcore(port, baud)
    deadline = time.monotonic() + 15
    while not pc.online and time.monotonic() < deadline:
        time.sleep(0.01)
    if not pc.online:
        raise SystemExit("printcore did not come online")
    gc = gcoder.LightGCode(lines)
    c0, t0 = _cpu(), time.monotonic()
    pc.startprint(gc)
    while pc.printing:
        time.sleep(0.005)
    dt, cpu = time.monotonic() - t0, _cpu() - c0
    pc.disconnect()
    return dt, cpu, len(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=6000)
    ap.add_argument("--no-printcore", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="camber-bench-"))
    gcode = tmp / "bench.gcode"
    cmds = write_job(gcode, args.lines, seed=1, header=True)
    mean_len = sum(len(encode_numbered(i + 2, c)) for i, c in enumerate(cmds)) / len(cmds)
    print(f"job: {len(cmds)} commands, mean numbered line {mean_len:.1f} bytes (with newline)")
    for baud, latency in ((115200, 2.0), (250000, 2.0)):
        raw = baud / 10.0 / mean_len
        flags = ["--latency-ms", str(latency)]
        with SimProc("marlin", tmp, flags, baud=baud, time_scale=0.0,
                     name=f"tty{baud}c") as sim:
            dt, cpu, n = run_camber(sim.port, gcode)
        rate = n / dt
        print(f"{baud} baud, {latency:g} ms latency: raw capacity {raw:.0f} lines/s; "
              f"camber {rate:.0f} lines/s ({100 * rate / raw:.0f}% of raw), "
              f"CPU {cpu / n * 1e4:.2f} s per 10k lines")
        if not args.no_printcore:
            with SimProc("marlin", tmp, flags, baud=baud, time_scale=0.0,
                         name=f"tty{baud}p") as sim:
                dt, cpu, n = run_printcore(sim.port, baud, cmds)
            prate = n / dt
            print(f"{'':>22}printcore {prate:.0f} lines/s ({100 * prate / raw:.0f}% of raw), "
                  f"CPU {cpu / n * 1e4:.2f} s per 10k lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
