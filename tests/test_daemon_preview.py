"""Layer previews read back from G-code: extrusion polylines per `;LAYER:` section."""

from __future__ import annotations

from pathlib import Path

import pytest

from camber.host import preview

GCODE = """; a tiny job
G28
G90
M83
G92 E0
;LAYER:0
G0 X10 Y10 Z0.2 F6000
G1 X20 Y10 E0.5 F1200
G1 X20 Y20 E0.5
G1 E-0.8 ; retract
G0 X30 Y30 Z0.8
G1 E0.8
G1 X40 Y30 Z0.25 E0.4
;LAYER:1
G91
G1 X5 Y0 Z0.1 E0.2
G90
G1 X50 Y40 Z0.5
M82
G92 E10
G1 X60 Y40 E10.5
G1 X70 Y40 E10.5
"""


def test_layers_and_paths(tmp_path: Path) -> None:
    f = tmp_path / "job.gcode"
    f.write_text(GCODE)
    p0 = preview.layer_paths(f, 0)
    assert p0["layer"] == 0 and p0["layer_count"] == 2
    assert p0["paths"] == [
        [[10.0, 10.0, 0.2], [20.0, 10.0, 0.2], [20.0, 20.0, 0.2]],
        [[30.0, 30.0, 0.8], [40.0, 30.0, 0.25]],
    ]
    p1 = preview.layer_paths(f, 1)
    assert p1["paths"][0] == [[40.0, 30.0, 0.25], [45.0, 30.0, 0.35]]
    # absolute E after M82 + G92: the first move extrudes, the second (same E) is a travel
    assert p1["paths"][1] == [[50.0, 40.0, 0.5], [60.0, 40.0, 0.5]]
    assert len(p1["paths"]) == 2
    with pytest.raises(IndexError):
        preview.layer_paths(f, 2)
