# Rotate-card task (paper App. G.1, Fig. 17): the LEAP Hand turns a card lying free on a table
# by 180 deg about the vertical with the index, middle and ring fingers (not the thumb), its
# centre kept where it was. The card is carried by the table through four support points
# (object.support_geoms) with the table's friction (mu_env) and smoothing (kappa_env).
name: leap_rotate_card
mjcf: ../mjcf/leap_rotate_card.xml

hand:
  fingertips: [index, middle, ring]
  fingertip_geoms: [if_tip, mf_tip, rf_tip]
object:
  joint: planar                # x, y (m), yaw (rad), z (m): the card's height above its rest
  geoms: [card]
  support_geoms: [card_s0, card_s1, card_s2, card_s3]
  held_joints: [card_z]        # the table carries the card: pressing on it builds force
env_geoms: [table]

params:
  h: 0.1
  kappa: 300.0
  horizon: 10
  ddp_iterations: 2
  K_a: 200.0
  mass_scale: 5.0
  mu: 1.0
  mu_env: 0.3                  # card on table, as the simulation's table
  # kappa_env (the table's own smoothing) stays kappa: with 1e6 / 1e7 the model's card rests
  # within 0.1 mm of the table and sticks below the friction cone, but the closed loop turned
  # it 35 / 12 deg in 90 s (tuning, one run each, task.step 0.03; 151 deg with kappa_env =
  # kappa, and with task.step 0.05 it reached the target)
  phi_active: 0.1
  gravity: [0.0, 0.0, -9.81]
  motor_ids: [1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15]   # as leap_open_door.yaml
  x_u_init: [0.0, 0.0, 0.0, 0.0]
  q_init:                      # index, middle, ring 1.7 mm above the card; thumb folded away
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
    object_pos: [100000.0, 100000.0, 10.0, 0.0]          # x, y [per m^2], yaw [per rad^2], z
    object_pos_terminal: [1000000.0, 1000000.0, 100.0, 0.0]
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
    # JSC (tracker.mode=jsc) alone; HFMC has no joint weight. The stretched fingers are
    # nearly singular along the card's normal: with W_q = Qq I the joint motion that builds a
    # missing normal force moves each fingertip about 3.6x more sideways (toward the palm,
    # -x) than down, and the fingertips drag the card off (0/4 on tuning seed 0). Qq_normal:
    # the joint weight along the motion that moves a force-tracked fingertip along its normal
    # alone (default Qq); 0 lets JSC press straight down. Qq 10 (default 1) holds the rest of
    # the joint motion against the control weight. docs/paper.md, "JSC". Qq is also the
    # joints-only fallback's weight (no usable tactile reading), in either mode.
    Qq: 10.0
    Qq_normal: 0.0
  task:
    goal: position
    target: [0.0, 0.0, 3.1416]   # card x, y (m), yaw (rad) in the hand frame; z targets 0
    step: 0.05                   # rad (or m) per planning step toward the target
    timeout: 90.0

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
  # the camera_pose driver's AprilTags (docs/hardware.md): four 30 mm tags flat on the card's
  # top face, one toward each corner, so that one stays clear of the fingertips as the card
  # turns (the paper sticks one tag on an extension of the card instead). Tag frame:
  # AprilTag's (x right, y down as printed, z into the card); pose = the tag frame in the
  # card's body frame [x, y, z, qx, qy, qz, qw] (its top face at z = +0.001 m)
  camera:
    family: tag36h11
    tags:
      - {id: 30, size: 0.03, pose: [0.028, 0.036, 0.0015, 1.0, 0.0, 0.0, 0.0]}
      - {id: 31, size: 0.03, pose: [-0.028, 0.036, 0.0015, 1.0, 0.0, 0.0, 0.0]}
      - {id: 32, size: 0.03, pose: [-0.028, -0.036, 0.0015, 1.0, 0.0, 0.0, 0.0]}
      - {id: 33, size: 0.03, pose: [0.028, -0.036, 0.0015, 1.0, 0.0, 0.0, 0.0]}
