# Open-box task, box D (paper Fig. 19): a deeper box whose heavy lid (0.15 kg) turns about a
# hinge 0.18 m from its free edge, opened to 25 deg; the planner knows its shape and mass.
# Everything else, tuning included, is box A's (with box A's earlier lid weights, 10 and
# 100, this lid never rose: 0/20 on seed 1000).
extends: leap_open_box.yaml
name: leap_open_box_d
mjcf: ../mjcf/leap_open_box_d.xml
params:
  task:
    target: 0.4363           # rad, 25 deg
