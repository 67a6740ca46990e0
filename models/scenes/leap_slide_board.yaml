# Slide-board task (paper App. G.1, Fig. 18): the LEAP Hand slides a light board lying free on
# a table 27 cm along y with the index, middle and ring fingers (not the thumb), its yaw and
# its sideways offset kept. The board is carried by the table through six support points
# (object.support_geoms, the table's friction mu_env); its height is held by the table
# (object.held_joints). Planning settings as the card's (leap_rotate_card.yaml) unless noted.
name: leap_slide_board
mjcf: ../mjcf/leap_slide_board.xml

hand:
  fingertips: [index, middle, ring]
  fingertip_geoms: [if_tip, mf_tip, rf_tip]
object:
  joint: planar                # x, y (m), yaw (rad), z (m): the board's height above its rest
  geoms: [board]
  support_geoms: [board_s0, board_s1, board_s2, board_s3, board_s4, board_s5]
  held_joints: [board_z]
env_geoms: [table]

params:
  h: 0.1
  kappa: 300.0
  horizon: 10
  ddp_iterations: 2
  K_a: 200.0
  mass_scale: 5.0
  mu: 1.0
  mu_env: 0.3                  # board on table, as the simulation's table
  phi_active: 0.1
  gravity: [0.0, 0.0, -9.81]
  motor_ids: [1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15]   # as leap_open_door.yaml
  x_u_init: [0.0, 0.0, 0.0, 0.0]
  q_init:                      # index, middle, ring 1.3 mm above the board; thumb folded away
    [0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.0, 0.0, 0.0, 0.0]
  x_ref_a:
    [0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.9, 0.0, 0.5, 0.3,
     0.0, 0.0, 0.0, 0.0]
  u_bound: 0.08
  weights:
    finger_reg: 0.1
    finger_reg_last_quarter: 0.1
    finger_terminal: 500.0
    # x [per m^2]: the board kept on its line, y: toward the target, yaw [per rad^2] kept
    object_pos: [100000.0, 10000.0, 1000.0, 0.0]
    object_pos_terminal: [1000000.0, 100000.0, 10000.0, 0.0]
    control: 0.04
    joint_limits: 0.0
    self_collision: 0.0
  beta1: 0.5
  beta2: 0.75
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
    Qf: 0.2              # the sphere's weights (see rotate_sphere.yaml for units)
    Qp: 10000.0
    Qp_orientation: 3.0
    lead: 0.1            # one knot ahead, as rotate_sphere.yaml
  task:
    goal: position
    target: [0.0, 0.27, 0.0]     # board x, y (m), yaw (rad) in the hand frame; z targets 0
    step: 0.005                  # m (or rad) per planning step toward the target
    timeout: 120.0

# Hardware sensors (docs/hardware.md). tactile: the Tac3D fingertips (the tac3d driver). Each
# pose is the sensor frame in its fingertip's distal body frame: the origin on the fingertip
# sphere (12 mm) halfway between the pad's side (-x, the side the finger flexes toward) and the
# tip (-y), z outward from the pad. The serial numbers are placeholders for the sensors' own.
sensors:
  tactile:
    port: 9988
    sensors:
      - {fingertip: index, sn: AD2-0065L, pose: [-0.0085, -0.0505, 0.0145, 0.5, -0.5, 0, 0.7071]}
      - {fingertip: middle, sn: AD2-0066L, pose: [-0.0085, -0.0505, 0.0145, 0.5, -0.5, 0, 0.7071]}
      - {fingertip: ring, sn: AD2-0067L, pose: [-0.0085, -0.0505, 0.0145, 0.5, -0.5, 0, 0.7071]}
  # the camera_pose driver's AprilTags (docs/hardware.md): four 40 mm tags flat on the board's
  # top face along its centre line, so that some stay clear of the fingertips over the whole
  # 27 cm slide. Tag frame: AprilTag's (x right, y down as printed, z into the board); pose =
  # the tag frame in the board's body frame [x, y, z, qx, qy, qz, qw] (its top face at
  # z = +0.006 m, its length along y)
  camera:
    family: tag36h11
    tags:
      - {id: 40, size: 0.04, pose: [0.0, -0.18, 0.0065, 1.0, 0.0, 0.0, 0.0]}
      - {id: 41, size: 0.04, pose: [0.0, -0.08, 0.0065, 1.0, 0.0, 0.0, 0.0]}
      - {id: 42, size: 0.04, pose: [0.0, 0.02, 0.0065, 1.0, 0.0, 0.0, 0.0]}
      - {id: 43, size: 0.04, pose: [0.0, 0.12, 0.0065, 1.0, 0.0, 0.0, 0.0]}
