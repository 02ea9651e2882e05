# Creality Ender-3 (stock, Marlin-based firmware).
# Sources (public specifications):
# - Creality Ender-3 product page / manual: build volume 220 x 220 x 250 mm, nozzle 0.4 mm,
#   filament 1.75 mm, max nozzle 255 C, max bed 110 C, print speed <= 180 mm/s (typ. 60 mm/s).
# - Marlin's config/examples/Creality/Ender-3: BAUDRATE 115200, X/Y_BED_SIZE 235 (printable 220
#   used here), Z_MAX_POS 250, DEFAULT_ACCELERATION 500, DEFAULT_RETRACT_ACCELERATION 500.
# - Cura's creality_ender3.def.json: machine_head_with_fans_polygon about -26..32 x -32..34 mm,
#   gantry_height 25 mm; retraction 5 mm at 45 mm/s (Bowden).
# The head's underside below is an estimate for the stock MK8-style hot end with its fan shroud:
# the shroud's lower edge sits about 5 mm above the tip at 15 mm out.
name: ender-3
description: Creality Ender-3, 220 x 220 x 250 mm, Bowden MK8 hot end with stock fan shroud
kind: gantry
protocol: marlin
baud: 115200
build_volume:
  x: {min: 0, max: 220}
  y: {min: 0, max: 220}
  z: {min: 0, max: 250}
bed_center: [110, 110]
bed_z: 0
nozzle_diameter: 0.4
filament_diameter: 1.75
layer_height: 0.2
speeds: {perimeter: 40, infill: 60, skin: 40, first_layer: 20, travel: 150, z: 5}
acceleration: {print: 500, travel: 500}
retraction: {length: 5.0, speed: 45, z_hop: 0.6}
temperatures: {hotend: 200, bed: 60}
gcode:
  start: |
    M140 S{bed_temp}
    M104 S{hotend_temp}
    G28
    G90
    M83
    M190 S{bed_temp}
    M109 S{hotend_temp}
    G92 E0
  prime: |
    G1 Z2.0 F3000
    G1 X0.1 Y20 Z0.3 F5000
    G1 X0.1 Y200 Z0.3 E15 F1500
    G1 X0.4 Y200 Z0.3 F5000
    G1 X0.4 Y20 Z0.3 E15 F1500
    G1 Z2.0 F3000
  end: |
    M104 S0
    M140 S0
    G91
    G1 E-2 F2700
    G1 Z10 F600
    G90
    G1 X0 Y{y_max} F3000
    M106 S0
    M84
head:
  # nozzle cone to r 3 at 2.5 mm; heater block r 10 from 5 mm; fan shroud r 15 from 5 mm.
  profile: [[0.4, 0.0], [3.0, 2.5], [3.0, 5.0], [15.0, 5.0]]
  gantry_height: 25
