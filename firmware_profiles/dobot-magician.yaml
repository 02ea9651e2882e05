# Dobot Magician with its 3D-printing kit, running the Marlin-based 3D-printing firmware
# (G-code on the same USB port at 115200 baud). Coordinates are the arm's own frame: origin on the
# J1 axis at the height of the J2 joint, x forward, z up (mm).
# Sources: Dobot Magician user guide (rear arm 135 mm, forearm 147 mm; joint ranges J1 -90..90,
# J2 0..85, J3 -10..95 degrees by specification; repeatability 0.2 mm; max speed 320 mm/s),
# Dobot Magician 3D printing kit guide (1.75 mm PLA, 0.4 mm nozzle, 150 x 150 x 150 mm build).
# The head's offset from the wrist and the table height are estimates for the printing kit:
# calibrate them on a real arm (they set where z = bed_z touches the table).
name: dobot-magician
description: Dobot Magician with 3D-printing kit, Marlin-based printing firmware over G-code
kind: arm
protocol: marlin
baud: 115200
build_volume:
  x: {min: 120, max: 320}
  y: {min: -160, max: 160}
  z: {min: -60, max: 100}
bed_center: [200, 0]
bed_z: -60
nozzle_diameter: 0.4
filament_diameter: 1.75
layer_height: 0.2
speeds: {perimeter: 15, infill: 20, skin: 15, first_layer: 10, travel: 50, z: 10}
acceleration: {print: 200, travel: 300}
retraction: {length: 2.0, speed: 25, z_hop: 1.0}
temperatures: {hotend: 200, bed: 0}
gcode:
  start: |
    M104 S{hotend_temp}
    G28
    G90
    M83
    M109 S{hotend_temp}
    G92 E0
  end: |
    M104 S0
    G91
    G1 Z10 F600
    G90
    M84
head:
  # printing-kit nozzle with a short cone and a compact heater block, no duct on the arm
  profile: [[0.5, 0.0], [2.5, 2.0], [4.0, 2.0], [4.0, 6.0], [10.0, 6.0]]
arm:
  rear_arm: 135
  forearm: 147
  head_offset: [50, -75]
  joint_limits:
    j1: {min: -90, max: 90}
    j2: {min: 0, max: 85}
    j3: {min: -10, max: 95}
    # The parallelogram linkage couples J2 and J3; no source gives the limit. This range
    # (J3 - J2 in -60..80 degrees) is an approximation from the arm's published working envelope.
    j3_minus_j2: {min: -60, max: 80}
streaming:
  rx_buffer: 128
