"""The extruder head as a solid of revolution: its underside u(r) and the names of its parts.

Built from ``profile.head``: (radius, height above the tip) points, linear between points, a
repeated radius is a vertical step, and beyond the last point the gantry (if the profile gives
``gantry_height``) spans the whole bed. Material closer to the nozzle axis than the tip's flat
radius plus one line width is the bead and its neighbour, pressed by the tip: exempt.

Units: mm, degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .profile import Profile

FloatArray = NDArray[np.float64]

_PART_NAMES = ("nozzle hex", "heater block", "fan duct")


@dataclass(frozen=True)
class HeadModel:
    """The head's underside as a function of the distance r from the nozzle axis.

    Attributes:
        radii: (P,) profile radii (mm), non-decreasing.
        heights: (P,) profile heights above the tip (mm).
        gantry: gantry/carriage height (mm) beyond the last radius, or None (nothing there).
        exempt: radius (mm) within which material is the bead and its neighbour (never collides).
        names: one name per non-vertical segment of the profile, from the axis outwards.
    """

    radii: FloatArray
    heights: FloatArray
    gantry: float | None
    exempt: float
    names: tuple[str, ...]

    @classmethod
    def from_profile(cls, profile: Profile) -> HeadModel:
        """The head of `profile` (exempt radius = tip radius + the profile's line width)."""
        pts = np.asarray(profile.head.profile, dtype=float).reshape(-1, 2)
        radii, heights = pts[:, 0].copy(), pts[:, 1].copy()
        rises = heights[1:] - heights[:-1]
        seg = np.flatnonzero(np.diff(radii) > 0)
        names: list[str] = []
        if len(seg) and rises[seg[0]] > 0:
            names.append("nozzle cone")
        others = len(seg) - len(names)
        if others == 1:
            names.append("heater block")
        else:
            names += [_PART_NAMES[j] if j < len(_PART_NAMES) else f"head part {j + 2}"
                      for j in range(others)]
        return cls(radii, heights, profile.head.gantry_height,
                   profile.head.tip_radius + profile.effective_line_width, tuple(names))

    @property
    def radius(self) -> float:
        """Outer radius of the profile (mm): beyond it only the gantry."""
        return float(self.radii[-1])

    def underside(self, r: ArrayLike) -> FloatArray:
        """u(r): height (mm) of the head's underside above the tip at distance r (mm).

        Exempt radii (r < `exempt`) give +inf (never collide); beyond the last radius the gantry
        height (or +inf). At a vertical step the lower height is taken (the edge belongs to the
        lower part).
        """
        ra = np.asarray(r, dtype=float)
        u = self._interp_low(ra)
        outer = np.inf if self.gantry is None else float(self.gantry)
        u = np.where(ra > self.radius, outer, u)
        return np.asarray(np.where(ra < self.exempt, np.inf, u), dtype=float)

    def _interp_low(self, r: FloatArray) -> FloatArray:
        """Piecewise-linear u without exemption or gantry; the lower height at steps."""
        rr, hh = self.radii, self.heights
        if len(rr) == 1:
            return np.full(r.shape, hh[0])
        # segment index: the last i with radii[i] <= r, but at a step prefer the lower side
        idx = np.clip(np.searchsorted(rr, r, side="right") - 1, 0, len(rr) - 2)
        r0, r1 = rr[idx], rr[idx + 1]
        h0, h1 = hh[idx], hh[idx + 1]
        span = np.where(r1 > r0, r1 - r0, 1.0)
        t = np.clip((r - r0) / span, 0.0, 1.0)
        u = h0 + t * (h1 - h0)
        # exactly at a profile radius (a vertical step there): the lowest height at that radius
        uniq, first = np.unique(rr, return_index=True)
        low = np.minimum.reduceat(hh, first)
        k = np.clip(np.searchsorted(uniq, r), 0, len(uniq) - 1)
        u = np.where(uniq[k] == r, low[k], u)
        return np.asarray(np.where(r < rr[0], 0.0, u), dtype=float)

    def breakpoints(self) -> tuple[FloatArray, FloatArray]:
        """Radii (mm) and underside heights (mm) where a closed-form bound must be checked.

        The exempt radius, every profile radius beyond it and the outer radius, with the lower
        height at vertical steps. A bound that is convex in r between these radii (linear rise
        minus a piecewise-linear underside) holds everywhere if it holds at these.
        """
        rs = np.unique(np.concatenate([[self.exempt], self.radii[self.radii > self.exempt]]))
        rs = rs[rs <= max(self.radius, self.exempt)]
        return rs, self._interp_low(rs)

    def part_name(self, r: ArrayLike) -> NDArray[np.int64]:
        """(...) index into `names` (len(names) = gantry) of the part at distance r (mm)."""
        ra = np.asarray(r, dtype=float)
        seg_r = self.radii[np.r_[np.diff(self.radii) > 0, False]]  # segment start radii
        idx = np.searchsorted(seg_r, ra, side="right") - 1
        idx = np.clip(idx, 0, max(len(self.names) - 1, 0))
        return np.asarray(np.where(ra > self.radius, len(self.names), idx), dtype=np.int64)

    def name_of(self, index: int) -> str:
        """The name for an index from :meth:`part_name`."""
        return self.names[index] if index < len(self.names) else "gantry"

    def uniform_slope_limit_deg(self, tolerance: float = 0.0) -> float:
        """Steepest uniform surface slope (degrees) the head clears: min over r of
        atan((u(r) + tolerance) / r) for r from the exempt radius to the outer radius."""
        rs, us = self.breakpoints()
        rs = rs[rs > 0]
        us = us[-len(rs):] if len(rs) else us
        if not len(rs):
            return 90.0
        return float(np.degrees(np.arctan(np.min((us + tolerance) / rs))))


def uniform_slope_limit(profile: Profile, tolerance: float = 0.0) -> float:
    """Convenience: :meth:`HeadModel.uniform_slope_limit_deg` of the profile's head."""
    return HeadModel.from_profile(profile).uniform_slope_limit_deg(tolerance)


def degrees_to_slope(deg: float) -> float:
    """tan of an angle given in degrees."""
    return math.tan(math.radians(deg))
