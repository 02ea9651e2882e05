"""Flow: filament fed per move, and the feed rate of each move.

Volumetric model (default). Layers are vertical offsets of one surface, so a bead of spacing s
(= the line width w; solid regions are filled at spacing w) over an XY length L_xy fills the
volume s * t * L_xy, where t is the local *vertical* thickness between this layer and the one
below, not the 3-D length of the move. The filament fed is E = s * t * L_xy / (pi (d_f / 2)^2).

Near the bed the lowest layers are cut off: where the layer below, S + c_{k-1}, holds no material
(its own mid-surface S + c_{k-1} - h/2 is under the bed, so its region does not reach there), the
material under layer k is the bed itself and t = S + c_k - bed_z (between h/2 and 3h/2 inside the
layer's region). Moves thinner than ``min_thickness`` extrude nothing.

Ellipse model (option, the paper's): the bead's section is an ellipse of width w and height t,
area pi w t / 4 (the paper's Eq. 5, A = pi w h, is four times that: an erratum), fed along the
3-D length of the move.

Units: mm, mm/s; E in mm of filament.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .profile import Speeds
from .surfaces import Surface
from .toolpath import EXTRUDING, MoveKind

FloatArray = NDArray[np.float64]
BeadModel = Literal["volumetric", "ellipse"]


def on_bed(surface: Surface, xy: FloatArray, layer: NDArray[np.int32], offsets: FloatArray,
           layer_height: float, bed_z: float) -> NDArray[np.bool_]:
    """Whether layer ``layer[i]`` at ``xy[i]`` ((M, 2) mm) lies on the bed: the layer below
    has no material there (its mid-surface is under the bed)."""
    top = surface.height(xy[:, 0], xy[:, 1]) + np.asarray(offsets, dtype=float)[layer]
    return np.asarray(top - 1.5 * layer_height < bed_z, dtype=bool)


def thickness(surface: Surface, xy: FloatArray, layer: NDArray[np.int32], offsets: FloatArray,
              layer_height: float, bed_z: float) -> FloatArray:
    """Local vertical thickness t (mm) of layer ``layer[i]`` at ``xy[i]`` ((M, 2) mm)."""
    top = surface.height(xy[:, 0], xy[:, 1]) + np.asarray(offsets, dtype=float)[layer]
    below_mid = top - 1.5 * layer_height  # mid-surface of the layer below
    return np.where(below_mid < bed_z, top - bed_z, layer_height)


def extrusion(points: FloatArray, kind: NDArray[np.int8], layer: NDArray[np.int32],
              offsets: FloatArray, surface: Surface, *, line_width: float, layer_height: float,
              filament_diameter: float, bed_z: float, model: BeadModel = "volumetric",
              min_thickness: float | None = None) -> FloatArray:
    """Filament length E (mm) of every move (M = N-1,) of a path ``points`` (N, 3).

    Non-extruding kinds get 0 (retraction is added by ``travel.py``). ``min_thickness``
    defaults to a quarter of the layer height.
    """
    n = len(points) - 1
    e = np.zeros(max(n, 0))
    if n <= 0:
        return e
    printing = np.isin(kind, EXTRUDING)
    idx = np.flatnonzero(printing)
    a = points[idx]
    b = points[idx + 1]
    mid = 0.5 * (a[:, :2] + b[:, :2])
    t = thickness(surface, mid, layer[idx], offsets, layer_height, bed_z)
    t_min = 0.25 * layer_height if min_thickness is None else min_thickness
    t = np.where(t >= t_min, t, 0.0)
    area_f = np.pi * (filament_diameter / 2.0) ** 2
    if model == "ellipse":
        length = np.linalg.norm(b - a, axis=1)
        volume = np.pi * line_width * t / 4.0 * length
    elif model == "volumetric":
        volume = line_width * t * np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    else:
        raise ValueError(f"unknown bead model {model!r}")
    e[idx] = volume / area_f
    return e


def feed_rates(kind: NDArray[np.int8], layer: NDArray[np.int32], speeds: Speeds,
               retract_speed: float, vertical: NDArray[np.bool_] | None = None,
               bed: NDArray[np.bool_] | None = None) -> FloatArray:
    """Feed rate (mm/s) of each move: by kind, the first layer's speed (as a cap) on layer 0
    and on every extrusion that lies on the bed (``bed``: curved layers reach the bed at their
    edges), travel speed for travels, ``retract_speed`` (mm/s of filament) for retractions and
    the z speed for ``vertical`` moves (lift and descend)."""
    table = np.full(max(int(MoveKind.UNRETRACT) + 1, 8), speeds.travel)
    table[MoveKind.RETRACT] = retract_speed
    table[MoveKind.UNRETRACT] = retract_speed
    table[MoveKind.WALL_OUTER] = speeds.perimeter
    table[MoveKind.WALL_INNER] = speeds.perimeter
    table[MoveKind.FILL] = speeds.infill
    table[MoveKind.SKIN] = speeds.skin
    feed = table[kind.astype(np.int64)]
    printing = np.isin(kind, EXTRUDING)
    first = printing & ((layer == 0) if bed is None else ((layer == 0) | bed))
    feed[first] = np.minimum(feed[first], speeds.first_layer)
    if vertical is not None:
        feed[vertical] = speeds.z
    return np.asarray(feed, dtype=float)
