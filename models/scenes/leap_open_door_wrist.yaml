# Open door with wrist movement (paper App. G.1): the open-door task (leap_open_door.yaml)
# with the hand on a wrist, the arm's flange in the paper: three slides (the wrist translates
# freely, +-5 cm here) and a hinge about the handle's x axis through its centre (+-30 deg).
# The wrist's joints lead x_a: x = [handle angle; wrist_x, wrist_y, wrist_z, wrist_roll; the
# 16 hand joints] (n_x = 21: the paper's 17 of the door plus the wrist). The hand frame is the
# wrist's base (the arm's), where the MJCF world is: every reading stays in it. Each wrist
# joint has a position servo (kp, kv: N/m and N s/m for a slide, N m/rad and N m s/rad for
# the hinge); the tracker models the wrist with these gains, the planner with K_a and
# u_bound below (per joint: m for the slides). Simulation only: a real wrist needs an arm
# driver (none yet). Three-finger grasps: inhand eval open-door --wrist --fingers ...
extends: leap_open_door.yaml
name: leap_open_door_wrist

wrist:
  - {name: wrist_x, type: slide, axis: [1, 0, 0], range: [-0.05, 0.05], kp: 5000.0, kv: 250.0}
  - {name: wrist_y, type: slide, axis: [0, 1, 0], range: [-0.05, 0.05], kp: 5000.0, kv: 250.0}
  - {name: wrist_z, type: slide, axis: [0, 0, 1], range: [-0.05, 0.05], kp: 5000.0, kv: 250.0}
  - {name: wrist_roll, type: hinge, axis: [1, 0, 0], pos: [-0.027, -0.036, -0.1],
     range: [-0.5236, 0.5236], kp: 100.0, kv: 5.0}

params:
  q_init:                                          # the wrist at rest, then the door's grasp
    [0.0, 0.0, 0.0, 0.0,
     0.66, 0.67, 1.30, 0.77,
     0.38, 0.0, 1.03, 1.05,
     0.74, -0.82, 1.33, 0.67,
     0.67, 1.33, 0.77, 1.40]
  x_ref_a:
    [0.0, 0.0, 0.0, 0.0,
     0.66, 0.67, 1.30, 0.77,
     0.38, 0.0, 1.03, 1.05,
     0.74, -0.82, 1.33, 0.67,
     0.67, 1.33, 0.77, 1.40]
  # the planning model's stiffness: a fingertip moved by a wrist slide is about as stiff as
  # one moved by a finger joint (200 N m/rad at ~8 cm: ~3e4 N/m)
  K_a: [30000.0, 30000.0, 30000.0, 500.0,
        200.0, 200.0, 200.0, 200.0, 200.0, 200.0, 200.0, 200.0,
        200.0, 200.0, 200.0, 200.0, 200.0, 200.0, 200.0, 200.0]
  weights:
    # a wrist slide's 8 cm (about a finger's lever) cost what a finger joint's radian costs in
    # the regulation toward x_ref_a and in the control cost (eq. 11); without it the planner
    # drove the wrist to its +-5 cm limits (tuning seed 0)
    joint_scale: [0.08, 0.08, 0.08, 1.0,
                  1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  # per planning step: 4 mm (4 cm/s) for a slide, 0.03 rad for the roll, the door's 0.08 rad
  # for the fingers
  u_bound: [0.004, 0.004, 0.004, 0.03,
            0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08,
            0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08, 0.08]
