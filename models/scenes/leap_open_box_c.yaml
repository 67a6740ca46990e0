# Open-box task, box C (paper Fig. 19): box A (leap_open_box.yaml) with a lacquered lid,
# friction 0.5 in the simulation against the planner's mu = 1, opened to 25 deg.
# Everything else, tuning included, is box A's.
extends: leap_open_box.yaml
name: leap_open_box_c
mjcf: ../mjcf/leap_open_box_c.xml
params:
  task:
    target: 0.4363           # rad, 25 deg
