"""Fault injection for the simulated firmwares, driven by one seeded random generator.

Spec syntax (``--faults``): comma-separated ``name=value`` items, for example
``corrupt=0.01,drop-ok=0.005,busy=0.01,resend-no-ok,reset-at=500``.

Marlin and Dobot:
- ``corrupt=P``: each byte in either direction has one bit flipped with probability P
  (never turning a byte into a line end; line ends themselves may be damaged).
- ``reset-at=N``: the board resets when it is about to execute its N-th command of the run.
- ``disconnect-at=N``: the port vanishes (pty closed, symlink removed) at the N-th command and
  comes back after ``--reconnect-after`` seconds as a freshly booted board.
Marlin only:
- ``drop-ok=P``: each ``ok`` is lost with probability P.
- ``busy=P``: each command is held with probability P for a busy storm of 2-6 s (simulated,
  scaled by ``--time-scale``; with time-scale 0, one to three ``echo:busy: processing`` at once).
- ``resend=P``: a correct numbered line is refused as a checksum mismatch with probability P.
- ``resend-no-ok``: no ``ok`` after ``Resend:`` (the firmware variant), a flag.
Dobot only:
- ``drop-reply=P``: each reply frame is lost with probability P.
- ``garbage=P``: with probability P per reply, 1-8 random bytes are sent before it.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from .errors import SimulatorInputError

_PROB = {"corrupt", "drop-ok", "busy", "resend", "drop-reply", "garbage"}
_COUNT = {"reset-at", "disconnect-at"}
_FLAGS = {"resend-no-ok"}
_MARLIN_ONLY = {"drop-ok", "busy", "resend", "resend-no-ok"}
_DOBOT_ONLY = {"drop-reply", "garbage"}
_EOL = (0x0A, 0x0D)


@dataclass
class FaultSpec:
    """Parsed fault settings (probabilities 0..1, counts as command numbers)."""

    corrupt: float = 0.0
    drop_ok: float = 0.0
    busy: float = 0.0
    resend: float = 0.0
    resend_no_ok: bool = False
    reset_at: int | None = None
    disconnect_at: int | None = None
    drop_reply: float = 0.0
    garbage: float = 0.0
    text: str = ""

    def to_dict(self) -> dict[str, object]:
        """The non-default settings, for the summary."""
        out: dict[str, object] = {}
        for key, value in self.__dict__.items():
            if key != "text" and value not in (0.0, False, None):
                out[key.replace("_", "-")] = value
        return out


def parse_faults(spec: str | None, firmware: str = "marlin") -> FaultSpec:
    """Parse a ``--faults`` spec for `firmware` ("marlin" or "dobot").

    Raises SimulatorInputError naming the bad item.
    """
    result = FaultSpec(text=spec or "")
    if not spec:
        return result
    for raw in spec.split(","):
        item = raw.strip()
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        value = value.strip()
        known = _PROB | _COUNT | _FLAGS
        if name not in known:
            raise SimulatorInputError(
                f"unknown fault {name!r} (known: {', '.join(sorted(known))})", "--faults")
        if firmware == "dobot" and name in _MARLIN_ONLY:
            raise SimulatorInputError(f"fault {name!r} applies to Marlin only", "--faults")
        if firmware == "marlin" and name in _DOBOT_ONLY:
            raise SimulatorInputError(f"fault {name!r} applies to the Dobot only", "--faults")
        attr = name.replace("-", "_")
        if name in _FLAGS:
            if sep and value not in ("1", "true", "yes"):
                raise SimulatorInputError(f"{name} is a flag and takes no value", "--faults")
            setattr(result, attr, True)
            continue
        if not sep or not value:
            raise SimulatorInputError(f"{name} needs a value ({name}=...)", "--faults")
        if name in _PROB:
            try:
                prob = float(value)
            except ValueError:
                raise SimulatorInputError(
                    f"{name}={value}: not a probability", "--faults") from None
            if not 0.0 <= prob <= 1.0:
                raise SimulatorInputError(f"{name}={value}: must be within 0..1", "--faults")
            setattr(result, attr, prob)
        else:
            try:
                count = int(value)
            except ValueError:
                raise SimulatorInputError(
                    f"{name}={value}: not a whole number", "--faults") from None
            if count < 1:
                raise SimulatorInputError(f"{name}={value}: must be >= 1", "--faults")
            setattr(result, attr, count)
    return result


@dataclass
class Faults:
    """The fault spec plus its seeded generator and counters of what was injected."""

    spec: FaultSpec
    seed: int = 0
    rng: random.Random = field(init=False)
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    def hit(self, prob: float, name: str) -> bool:
        """True with probability `prob` (and counted under `name`)."""
        if prob <= 0.0 or self.rng.random() >= prob:
            return False
        self.counts[name] = self.counts.get(name, 0) + 1
        return True

    def corrupt(self, data: bytes, direction: str) -> bytes:
        """Flip one bit in each byte with probability spec.corrupt; never creates a line end."""
        prob = self.spec.corrupt
        if prob <= 0.0 or not data:
            return data
        rng = self.rng
        out: bytearray | None = None
        # Geometric skipping keeps this cheap for small probabilities.
        i = self._skip(prob)
        while i < len(data):
            if out is None:
                out = bytearray(data)
            for _ in range(8):
                flipped = out[i] ^ (1 << rng.randrange(8))
                if flipped not in _EOL:
                    out[i] = flipped
                    self.counts[f"corrupt_{direction}"] = (
                        self.counts.get(f"corrupt_{direction}", 0) + 1)
                    break
            i += 1 + self._skip(prob)
        return bytes(out) if out is not None else data

    def _skip(self, prob: float) -> int:
        """How many bytes pass untouched before the next corrupted one."""
        if prob >= 1.0:
            return 0

        skip = math.log1p(-self.rng.random()) / math.log1p(-prob) if prob > 1e-300 else math.inf
        return int(skip) if skip < 1 << 62 else 1 << 62  # tiny probabilities never hit
