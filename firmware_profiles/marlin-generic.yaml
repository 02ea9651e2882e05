# A generic Marlin 2.1 Cartesian printer with a bare E3D V6-like hot end (no fan duct).
# The head geometry is what the clearance tests rely on; change a copy, not this file.
name: marlin-generic
description: Generic Marlin 2.1 printer, 220 x 220 x 250 mm, E3D V6-like head without fan duct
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
speeds: {perimeter: 30, infill: 50, skin: 30, first_layer: 20, travel: 120, z: 10}
acceleration: {print: 1000, travel: 1500}
retraction: {length: 0.8, speed: 35, z_hop: 0.6}
temperatures: {hotend: 210, bed: 60}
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
    G1 Z0.3 F600
    G1 X5 Y20 F6000
    G1 X5 Y120 E12 F1200
    G1 X5.4 Y120 F6000
    G1 X5.4 Y20 E12 F1200
    G1 Z2 F600
  end: |
    M104 S0
    M140 S0
    G91
    G1 Z5 F600
    G90
    G1 X0 Y{y_max} F6000
    M84
head:
  # (radius mm, height above the tip mm) of the head's underside, E3D V6-like:
  # tip flat to r 0.5; 45-degree cone to r 2.5 at 2 mm; nozzle hex r 4 from 2 mm up;
  # heater block r 12 from 6 mm up. Carriage and X gantry from 25 mm up across the whole bed.
  profile: [[0.5, 0.0], [2.5, 2.0], [4.0, 2.0], [4.0, 6.0], [12.0, 6.0]]
  gantry_height: 25
streaming:
  rx_buffer: 128
  one_line_at_a_time: false
