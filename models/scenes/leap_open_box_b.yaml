# Open-box task, box B (paper Fig. 19): box A (leap_open_box.yaml) with a heavier lid
# (0.08 kg) and a rib under its free edge that only the simulation has (the object geom is
# the plate), opened to 35 deg. Everything else, tuning included, is box A's.
extends: leap_open_box.yaml
name: leap_open_box_b
mjcf: ../mjcf/leap_open_box_b.xml
params:
  task:
    target: 0.6109           # rad, 35 deg
