# Slide-board task (paper Sec. V): LEAP Hand slides and turns a board on a table with its
# fingertips. A planar object (x, y, yaw): new files, no new code.
name: leap_slide_board
mjcf: ../mjcf/leap_slide_board.xml

hand:
  fingertips: [index, middle, ring, thumb]
  fingertip_geoms: [if_tip, mf_tip, rf_tip, th_tip]
object:
  joint: planar
  geoms: [board]
env_geoms: [table]

params:
  h: 0.1
  kappa: 100.0
  horizon: 10
  ddp_iterations: 2
  K_a: 200.0
  mass_scale: 5.0
  mu: 1.0
  phi_active: 0.1
  gravity: [0.0, 0.0, -9.81]
  motor_ids: [1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15]
  x_u_init: [0.0, 0.0, 0.0]                        # board x, y (m), yaw (rad)
  q_init:                                          # model order (see motor_ids)
    [0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     1.785, 0.005, 0.467, 0.0]
  x_ref_a:
    [0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     1.785, 0.005, 0.467, 0.0]
  u_bound: 0.08
  weights:
    finger_reg: 0.1
    finger_reg_last_quarter: 0.1
    finger_terminal: 500.0
    object_pos: 10.0             # board (x, y, yaw) error, running
    object_pos_terminal: 100.0
    control: 0.04
    joint_limits: 0.0
    self_collision: 0.0
  beta1: 0.5
  beta2: 0.75
  warmstart_resample: 0.5
  force_ref_scale: 0.01
  tracker:
    K_P: 4.0
    K_D: 1.0
    K_e: 200.0
    T: 0.3
    dt: 0.03
    force_threshold: 0.5
    force_soft_k: 0.04
    force_soft_L: 2.0
    force_ref_cap: 2.0
    Qf: 0.2              # placeholder: the sphere's weights (see rotate_sphere.yaml for units)
    Qp: 10000.0
    Qp_orientation: 3.0
  task:
    goal: position
    target: [0.03, 0.0, 0.0]     # board x, y, yaw
    timeout: 60.0
