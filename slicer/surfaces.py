"""Slicing surfaces: height fields z = S(x, y). Layer k is the offset copy z = S(x, y) + c_k.

Every family gives its value, gradient and a bound on its curvature, vectorized over arrays of
points. Because each layer is a graph over XY, projecting a layer onto XY is one-to-one, so all
2-D work (polygons, offsets, infill) happens in XY.

Units: x, y, z in mm; slopes in degrees.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import SlicerInputError

FloatArray = NDArray[np.float64]


@runtime_checkable
class Surface(Protocol):
    """A height field z = S(x, y) in the placed part's (machine) coordinates."""

    def height(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        """S(x, y) in mm for arrays of x, y (mm), broadcast together."""
        ...

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(dS/dx, dS/dy), dimensionless, for arrays of x, y (mm)."""
        ...

    @property
    def max_second_derivative(self) -> float:
        """An upper bound on |d^2 S / ds^2| along any XY direction (1/mm): sets subdivision.

        The deviation of S from its chord over an XY length l is at most this * l^2 / 8.
        """
        ...

    def spec(self) -> str:
        """The `--surface` text that gives this surface back."""
        ...


@dataclass(frozen=True)
class Planar:
    """S = 0: ordinary flat layers."""

    def height(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        xa, _ = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.zeros(xa.shape)

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        z = self.height(x, y)
        return z, z.copy()

    @property
    def max_second_derivative(self) -> float:
        return 0.0

    def spec(self) -> str:
        return "planar"


@dataclass(frozen=True)
class Quadratic:
    """The paper's family: S = A (x - x0)^2 + B (y - y0)^2, with x0, y0 absolute (mm).

    B = 0: cylindrical; A, B of one sign: elliptic; opposite signs: hyperbolic paraboloid.
    A, B in 1/mm.
    """

    A: float
    B: float
    x0: float = 0.0
    y0: float = 0.0

    def height(self, x: ArrayLike, y: ArrayLike) -> FloatArray:
        dx = np.asarray(x, dtype=float) - self.x0
        dy = np.asarray(y, dtype=float) - self.y0
        return np.asarray(self.A * dx * dx + self.B * dy * dy, dtype=float)

    def gradient(self, x: ArrayLike, y: ArrayLike) -> tuple[FloatArray, FloatArray]:
        dx = np.asarray(x, dtype=float) - self.x0
        dy = np.asarray(y, dtype=float) - self.y0
        gx, gy = np.broadcast_arrays(2.0 * self.A * dx, 2.0 * self.B * dy)
        return np.array(gx, dtype=float), np.array(gy, dtype=float)

    @property
    def max_second_derivative(self) -> float:
        return 2.0 * max(abs(self.A), abs(self.B))

    def spec(self) -> str:
        return f"quadratic:A={self.A:g},B={self.B:g},x0={self.x0:g},y0={self.y0:g}"


def slope_deg(surface: Surface, x: ArrayLike, y: ArrayLike) -> FloatArray:
    """The surface's steepest slope at (x, y), in degrees from horizontal."""
    gx, gy = surface.gradient(x, y)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


@dataclass(frozen=True)
class SurfaceSpec:
    """A parsed `--surface` value before placement.

    For `quadratic`, x0 and y0 are measured from the centre of the part's XY bounding box;
    :meth:`place` turns them into absolute coordinates. `auto` is resolved by the clearance
    module (fit to the part's top, then reduce curvature until the head clears).
    """

    family: str
    A: float = 0.0
    B: float = 0.0
    x0: float = 0.0
    y0: float = 0.0

    def place(self, centre_x: float, centre_y: float) -> Surface:
        """The surface in machine coordinates for a part whose XY bbox centre is given (mm)."""
        if self.family == "planar":
            return Planar()
        if self.family == "quadratic":
            return Quadratic(self.A, self.B, centre_x + self.x0, centre_y + self.y0)
        raise SlicerInputError(f"surface '{self.family}' must be resolved before placement")


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_surface(text: str) -> SurfaceSpec:
    """Parse `planar`, `auto` or `quadratic:A=<a>,B=<b>[,x0=<mm>][,y0=<mm>]`."""
    t = text.strip()
    if t in ("planar", "auto"):
        return SurfaceSpec(t)
    m = re.fullmatch(r"quadratic:(.*)", t)
    if not m:
        raise SlicerInputError(
            f"bad surface '{text}': expected planar, auto or quadratic:A=<a>,B=<b>[,x0=..][,y0=..]"
        )
    values: dict[str, float] = {}
    for part in m.group(1).split(","):
        km = re.fullmatch(rf"\s*(A|B|x0|y0)\s*=\s*({_NUM})\s*", part)
        if not km:
            raise SlicerInputError(f"bad surface '{text}': cannot read '{part}'")
        if km.group(1) in values:
            raise SlicerInputError(f"bad surface '{text}': {km.group(1)} given twice")
        values[km.group(1)] = float(km.group(2))
    if "A" not in values or "B" not in values:
        raise SlicerInputError(f"bad surface '{text}': quadratic needs both A and B")
    if not all(math.isfinite(v) for v in values.values()):
        raise SlicerInputError(f"bad surface '{text}': values must be finite")
    return SurfaceSpec("quadratic", values["A"], values["B"], values.get("x0", 0.0),
                       values.get("y0", 0.0))
