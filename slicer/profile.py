"""The firmware profile schema: what a machine is, how it is driven, and the head's shape.

Pure data (pydantic models). Reading the YAML files is the host's job (`camber.host.profiles`);
the slicer and the clearance check take a validated :class:`Profile`.

Units: mm, mm/s, mm/s^2, degrees, degrees Celsius, seconds.
"""

from __future__ import annotations

import itertools
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)



class Range(_Strict):
    """A closed interval [min, max] in mm."""

    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if not self.max > self.min:
            raise ValueError("max must be greater than min")
        return self


class BuildVolume(_Strict):
    """Axis ranges the machine may move in, in the machine's own frame (mm)."""

    x: Range
    y: Range
    z: Range


class Speeds(_Strict):
    """Feed rates in mm/s."""

    perimeter: float = Field(30.0, gt=0)
    infill: float = Field(50.0, gt=0)
    skin: float = Field(30.0, gt=0)
    first_layer: float = Field(20.0, gt=0)
    travel: float = Field(120.0, gt=0)
    z: float = Field(10.0, gt=0)


class Acceleration(_Strict):
    """Accelerations in mm/s^2 for the time estimate."""

    print: float = Field(1000.0, gt=0)
    travel: float = Field(1500.0, gt=0)


class Retraction(_Strict):
    """Filament retraction on travel: length (mm of filament), speed (mm/s), z-hop (mm)."""

    length: float = Field(0.8, ge=0)
    speed: float = Field(35.0, gt=0)
    z_hop: float = Field(0.6, ge=0)


class Temperatures(_Strict):
    """Default temperatures in degrees Celsius (0 = heater not used)."""

    hotend: float = Field(210.0, ge=0, le=320)
    bed: float = Field(60.0, ge=0, le=130)


class GcodeTemplates(_Strict):
    """Start, prime and end G-code. `{hotend_temp}`, `{bed_temp}`, `{z_max}`, `{x_min}`... are
    filled in with str.format_map (see `camber.slicer.gcode`)."""

    start: str = ""
    prime: str = ""
    end: str = ""


class HeadGeometry(_Strict):
    """The head as a solid of revolution around the nozzle axis.

    `profile` lists (radius mm, height above the nozzle tip mm) points of the head's underside,
    sorted by radius. Between two points the underside is linear; a repeated radius is a vertical
    step. The first point is the edge of the tip's flat face (height 0). Beyond the last point the
    head has no material below `gantry_height` (if given): the X carriage and gantry, which span
    the whole bed on a gantry printer.
    """

    profile: list[tuple[float, float]] = Field(min_length=1)
    gantry_height: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _check_profile(self) -> HeadGeometry:
        radii = [p[0] for p in self.profile]
        heights = [p[1] for p in self.profile]
        if any(r < 0 for r in radii) or any(h < 0 for h in heights):
            raise ValueError("radius and height must be >= 0")
        if any(b < a for a, b in itertools.pairwise(radii)):
            raise ValueError("points must be sorted by radius")
        if heights[0] != 0:
            raise ValueError("the first point is the tip's edge and must have height 0")
        return self

    @property
    def tip_radius(self) -> float:
        """Radius of the tip's flat face (mm)."""
        return self.profile[0][0]


class JointLimits(_Strict):
    """Joint ranges in degrees."""

    j1: Range
    j2: Range
    j3: Range
    # Coupled limit of the parallel linkage: j3 - j2 must stay within this range (degrees).
    j3_minus_j2: Range | None = None


class ArmGeometry(_Strict):
    """A SCARA-like 4-axis arm such as the Dobot Magician (lengths in mm, angles in degrees).

    The arm's frame: origin on the J1 axis at the height of the J2 joint, x forward, z up.
    `head_offset` is the nozzle tip's offset from the wrist: radial (away from the J1 axis) and
    vertical (negative: below the wrist).
    """

    rear_arm: float = Field(gt=0)
    forearm: float = Field(gt=0)
    head_offset: tuple[float, float] = (0.0, 0.0)
    joint_limits: JointLimits


class StreamingOptions(_Strict):
    """How the host feeds the firmware."""

    rx_buffer: int = Field(128, ge=32)
    one_line_at_a_time: bool = False
    ok_timeout: float = Field(0.5, gt=0)


class Profile(_Strict):
    """A whole firmware profile (one YAML file in firmware_profiles/)."""

    name: str = Field(min_length=1)
    description: str = ""
    kind: Literal["gantry", "arm"]
    protocol: Literal["marlin", "dobot"]
    baud: int = Field(115200, gt=0)
    build_volume: BuildVolume
    bed_center: tuple[float, float]
    bed_z: float = 0.0
    nozzle_diameter: float = Field(gt=0)
    filament_diameter: float = Field(gt=0)
    line_width: float | None = Field(None, gt=0)
    layer_height: float = Field(0.2, gt=0)
    speeds: Speeds = Speeds()
    acceleration: Acceleration = Acceleration()
    retraction: Retraction = Retraction()
    temperatures: Temperatures = Temperatures()
    gcode: GcodeTemplates = GcodeTemplates()
    head: HeadGeometry
    arm: ArmGeometry | None = None
    streaming: StreamingOptions = StreamingOptions()

    @model_validator(mode="after")
    def _check(self) -> Profile:
        if self.kind == "arm" and self.arm is None:
            raise ValueError("an arm profile needs the 'arm' section")
        bx, by = self.bed_center
        v = self.build_volume
        if not (v.x.min <= bx <= v.x.max and v.y.min <= by <= v.y.max):
            raise ValueError("bed_center must lie inside build_volume")
        if not (v.z.min <= self.bed_z <= v.z.max):
            raise ValueError("bed_z must lie inside build_volume.z")
        return self

    @property
    def effective_line_width(self) -> float:
        """Extrusion line width in mm (1.2 x nozzle unless the profile sets it)."""
        return self.line_width if self.line_width is not None else 1.2 * self.nozzle_diameter
