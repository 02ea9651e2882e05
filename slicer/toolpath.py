"""The toolpath of a whole job as flat arrays: what the slicer makes and everything else reads
(the clearance check, the G-code writer, the plan picture, the dashboard preview).

Move i goes from ``points[i]`` to ``points[i + 1]``. A retraction or unretraction is a move of
zero length with negative or positive ``e``. Units: mm, mm/s, mm of filament.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray


class MoveKind(IntEnum):
    """What a move does. The names of the printing kinds are Cura's `;TYPE:` names."""

    TRAVEL = 0
    WALL_OUTER = 1
    WALL_INNER = 2
    FILL = 3
    SKIN = 4
    RETRACT = 5
    UNRETRACT = 6


#: `;TYPE:` comment text for each printing kind (Cura's names, read by other tools).
TYPE_NAMES = {
    MoveKind.WALL_OUTER: "WALL-OUTER",
    MoveKind.WALL_INNER: "WALL-INNER",
    MoveKind.FILL: "FILL",
    MoveKind.SKIN: "SKIN",
}

EXTRUDING = np.array([MoveKind.WALL_OUTER, MoveKind.WALL_INNER, MoveKind.FILL, MoveKind.SKIN])


@dataclass(frozen=True)
class Toolpath:
    """All moves of a job, in order.

    Attributes:
        points: (N, 3) float64, machine coordinates in mm; points[0] is where the job starts.
        kind: (N-1,) int8 MoveKind of each move.
        layer: (N-1,) int32 layer index k of each move (-1 for moves before the first layer).
        e: (N-1,) float64 filament length fed by each move (mm; negative for a retraction).
        feed: (N-1,) float64 feed rate of each move (mm/s).
        layer_offsets: (L,) float64 c_k of each layer (mm): layer k lies on S(x, y) + c_k.
    """

    points: NDArray[np.float64]
    kind: NDArray[np.int8]
    layer: NDArray[np.int32]
    e: NDArray[np.float64]
    feed: NDArray[np.float64]
    layer_offsets: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = len(self.points) - 1
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError("points must have shape (N, 3)")
        for name in ("kind", "layer", "e", "feed"):
            if len(getattr(self, name)) != max(n, 0):
                raise ValueError(f"{name} must have one entry per move ({n})")

    @property
    def n_moves(self) -> int:
        """Number of moves (N - 1)."""
        return max(len(self.points) - 1, 0)

    @property
    def extruding(self) -> NDArray[np.bool_]:
        """(N-1,) bool: which moves deposit material."""
        return np.isin(self.kind, EXTRUDING)

    def xy_lengths(self) -> NDArray[np.float64]:
        """(N-1,) XY length of each move in mm."""
        d = np.diff(self.points[:, :2], axis=0)
        return np.asarray(np.hypot(d[:, 0], d[:, 1]), dtype=float)

    def lengths(self) -> NDArray[np.float64]:
        """(N-1,) 3-D length of each move in mm."""
        return np.asarray(np.linalg.norm(np.diff(self.points, axis=0), axis=1), dtype=float)
