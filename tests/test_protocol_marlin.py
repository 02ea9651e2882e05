"""The Marlin protocol layer: parsing every kind of firmware line, encoding numbered lines."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from camber.host.protocol import marlin as m

# ---------------------------------------------------------------------------------------------
# examples from Marlin 2.1, Repetier, Klipper and OctoPrint's virtual printer


def test_ok_dialects() -> None:
    assert m.parse_line("ok") == m.Ok()
    assert m.parse_line("ok\r\n") == m.Ok()
    assert m.parse_line("ok N12 P15 B3") == m.Ok(n=12, planner=15, buffer=3)
    assert m.parse_line("ok 123") == m.Ok(n=123)  # Repetier
    ok = m.parse_line("ok T:21.00 /0.00 B:20.50 /60.00 @:0 B@:0")
    assert isinstance(ok, m.Ok) and ok.n is None
    assert ok.temps == {"hotend": (21.0, 0.0), "bed": (20.5, 60.0)}


def test_resend_dialects() -> None:
    for text in ("Resend: 7", "Resend:7", "resend: N7", "rs N7", "rs 7", "RS:7"):
        assert m.parse_line(text) == m.Resend(7), text


def test_line_errors() -> None:
    e = m.parse_line("Error:checksum mismatch, Last Line: 41")
    assert e == m.LineError("checksum", 41, "checksum mismatch, Last Line: 41")
    e2 = m.parse_line("Error:Line Number is not Last Line Number+1, Last Line: 9")
    assert isinstance(e2, m.LineError) and e2.kind == "line_number" and e2.last_line == 9
    e3 = m.parse_line("Error:No Checksum with line number, Last Line: 0")
    assert isinstance(e3, m.LineError) and e3.kind == "no_checksum" and e3.last_line == 0


def test_fatal_busy_start_misc() -> None:
    assert isinstance(m.parse_line("Error:Printer halted. kill() called!"), m.Fatal)
    assert isinstance(m.parse_line("!! Shutdown due to webhooks request"), m.Fatal)
    assert isinstance(m.parse_line("Error:Printer stopped due to errors. Fix the error and use "
                                   "M999 to restart."), m.Fatal)
    assert isinstance(m.parse_line("Error:Heating failed, system stopped!"), m.ErrorMessage)
    assert m.parse_line("echo:busy: processing") == m.Busy("processing")
    assert m.parse_line("busy: paused for user") == m.Busy("paused for user")
    assert m.parse_line("start") == m.Start()
    assert m.parse_line("wait") == m.Wait()
    assert m.parse_line('echo:Unknown command: "X123"') == m.UnknownCommand("X123")
    assert m.parse_line("echo:SD card ok") == m.Echo("SD card ok")
    assert m.parse_line("// action:pause") == m.Echo("action:pause")
    assert m.parse_line("") is None and m.parse_line("  \r") is None
    assert m.parse_line("Marlin 2.1.2") == m.Message("Marlin 2.1.2")


def test_reports() -> None:
    t = m.parse_line(" T:200.12 /210.00 B:59.80 /60.00 @:127 B@:0")
    assert t == m.Temperature({"hotend": (200.12, 210.0), "bed": (59.8, 60.0)})
    t2 = m.parse_line("T:180.1 E:0 W:?")  # M109 waiting
    assert isinstance(t2, m.Temperature) and t2.temps["hotend"] == (180.1, None)
    t3 = m.parse_line("T:200.0 /200.0 T0:200.0 /200.0 T1:25.0 /0.0 B:60.0 /60.0")
    assert isinstance(t3, m.Temperature) and t3.temps["hotend1"] == (25.0, 0.0)
    p = m.parse_line("X:10.00 Y:20.50 Z:0.30 E:1.25 Count X:800 Y:1640 Z:120")
    assert p == m.Position(10.0, 20.5, 0.3, 1.25)
    fw = m.parse_line("FIRMWARE_NAME:Marlin 2.1.2 (Github) SOURCE_CODE_URL:github.com/Marlin "
                      "PROTOCOL_VERSION:1.0 MACHINE_TYPE:3D Printer EXTRUDER_COUNT:1")
    assert isinstance(fw, m.FirmwareInfo) and fw.name == "Marlin 2.1.2 (Github)"
    assert fw.fields["EXTRUDER_COUNT"] == "1" and fw.fields["MACHINE_TYPE"] == "3D Printer"
    assert m.parse_line("Cap:EMERGENCY_PARSER:1") == m.Capability("EMERGENCY_PARSER", True)
    assert m.parse_line("Cap:AUTOREPORT_TEMP:0") == m.Capability("AUTOREPORT_TEMP", False)


def test_encoding_known_values() -> None:
    # printcore's own probe line and a classic example: checksums computed by hand (XOR)
    assert m.encode_numbered(-1, "M110 N-1") == b"N-1 M110 N-1*125\n"
    body = b"N1 G1 X10"
    cs = 0
    for b in body:
        cs ^= b
    assert m.encode_numbered(1, "G1 X10") == body + b"*%d\n" % cs
    assert m.strip_comment("G1 X1 ; move ;; more") == "G1 X1"
    assert m.strip_comment(";LAYER:3") == ""
    assert m.encode_unnumbered("M105") == b"M105\n"
    assert m.command_code("g01 x1") == "G1" and m.command_code("M109 S200") == "M109"
    assert m.fits(1, "G1 " + "X" * 80) and not m.fits(1, "G1 " + "X" * 95)


# ---------------------------------------------------------------------------------------------
# properties

commands = st.text(
    alphabet=st.characters(min_codepoint=32, max_codepoint=126, exclude_characters=";*"),
    min_size=1, max_size=80,
).map(str.strip).filter(bool)


@given(st.integers(min_value=0, max_value=10**9), commands)
def test_encode_decode_roundtrip(n: int, cmd: str) -> None:
    raw = m.encode_numbered(n, cmd)
    assert raw.endswith(b"\n") and raw.count(b"\n") == 1
    assert m.decode_numbered(raw) == (n, cmd)
    assert m.numbered_length(n, cmd) == len(raw) - 1


@given(st.integers(min_value=0, max_value=10**6), commands,
       st.integers(min_value=0), st.integers(min_value=1, max_value=255))
def test_any_single_byte_corruption_is_detected(n: int, cmd: str, pos: int, flip: int) -> None:
    """A flipped byte anywhere in the line body either breaks the checksum or the number."""
    raw = bytearray(m.encode_numbered(n, cmd))
    i = pos % (len(raw) - 1)  # not the newline
    raw[i] ^= flip
    decoded = m.decode_numbered(bytes(raw))
    assert decoded != (n, cmd)


@given(st.integers(min_value=0, max_value=10**7), st.integers(min_value=0, max_value=15),
       st.integers(min_value=0, max_value=7))
def test_advanced_ok_fields(n: int, p: int, b: int) -> None:
    assert m.parse_line(f"ok N{n} P{p} B{b}") == m.Ok(n=n, planner=p, buffer=b)


@given(st.integers(min_value=0, max_value=10**7), st.sampled_from(
    ["Resend: {}", "Resend:{}", "rs N{}", "rs {}", "resend {}"]))
def test_resend_forms(n: int, form: str) -> None:
    assert m.parse_line(form.format(n)) == m.Resend(n)


temps = st.floats(min_value=-20, max_value=400, allow_nan=False).map(lambda v: round(v, 2))


@given(temps, temps, temps, temps, st.booleans())
def test_temperature_reports(ta: float, tt: float, ba: float, bt: float, with_ok: bool) -> None:
    text = f"T:{ta:.2f} /{tt:.2f} B:{ba:.2f} /{bt:.2f} @:0 B@:0"
    ev = m.parse_line(("ok " if with_ok else " ") + text)
    got = ev.temps if isinstance(ev, m.Ok | m.Temperature) else None
    assert got == {"hotend": (ta, tt), "bed": (ba, bt)}
    assert isinstance(ev, m.Ok) == with_ok


@given(st.text(max_size=200))
def test_parser_never_raises(text: str) -> None:
    m.parse_line(text)


@given(st.lists(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126),
                        max_size=40), max_size=20),
       st.lists(st.integers(min_value=1, max_value=17), min_size=1, max_size=50),
       st.booleans())
def test_splitter_any_chunking(lines: list[str], cuts: list[int], crlf: bool) -> None:
    data = b"".join(s.encode() + (b"\r\n" if crlf else b"\n") for s in lines)
    sp = m.LineSplitter()
    out: list[str] = []
    pos, k = 0, 0
    while pos < len(data):
        step = cuts[k % len(cuts)]
        out += sp.feed(data[pos:pos + step])
        pos += step
        k += 1
    assert out == lines


def test_splitter_caps_runaway_line() -> None:
    sp = m.LineSplitter(max_line=10)
    assert sp.feed(b"x" * 25) == ["x" * 10, "x" * 10]
    assert sp.feed(b"\n") == ["x" * 5]
