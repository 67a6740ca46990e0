# Open-box task (paper App. G.1, Fig. 19), box A: the LEAP Hand lifts a hinged lid with the
# index, middle and ring fingers (not the thumb) to a target angle. A scene of its own.
name: leap_open_box
mjcf: ../mjcf/leap_open_box.xml

hand:
  fingertips: [index, middle, ring]
  fingertip_geoms: [if_tip, mf_tip, rf_tip]
object:
  joint: hinge
  geoms: [lid]
env_geoms: [box]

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
  motor_ids: [1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15]   # as leap_open_door.yaml
  x_u_init: [0.0]                                  # lid angle (rad): closed
  q_init:                      # index, middle, ring 2 mm in front of the lid's front face
    [0.96, 0.0, 0.309, 0.216,
     0.96, 0.0, 0.309, 0.216,
     0.96, 0.0, 0.309, 0.216,
     0.0, 0.0, 0.0, 0.0]
  x_ref_a:
    [0.96, 0.0, 0.309, 0.216,
     0.96, 0.0, 0.309, 0.216,
     0.96, 0.0, 0.309, 0.216,
     0.0, 0.0, 0.0, 0.0]
  u_bound: 0.08
  weights:
    finger_reg: 0.1
    finger_reg_last_quarter: 0.1
    finger_terminal: 500.0
    # lid angle error, running and terminal: 10x the door's (10, 100). Tuning seed 0, 4
    # trials of 30 s, (10, 100) -> (100, 1000): box A 8 deg after 10.4 -> 3.7 s, final
    # 9.98 -> 9.67 deg; box B 7.3 -> 2.4 s, 13.1 -> 9.7 deg; box C 7.0 -> 6.4 s, 4.9 ->
    # 5.4 deg; box D, which never lifted with (10, 100), 0/2 -> 4/4
    object_pos: 100.0
    object_pos_terminal: 1000.0
    control: 0.04
    joint_limits: 0.0
    self_collision: 0.0
  beta1: 0.5
  beta2: 0.75
  hold_deg: [2.0, 5.0]
  hold_gap: 0.006
  tracker:
    K_P: 4.0
    K_D: 1.0
    K_e: 200.0
    T: 0.3
    dt: 0.03
    force_threshold: 0.5
    force_soft_k: 0.04
    # eq. (24)'s cap: 8 N, not the sphere's 2 N; lifting the lid needs the force (tuning seed
    # 0, 4 trials of 30 s: the lid within 8 deg of 30 deg in 0/4 with 2 N, 4/4 with 5 N
    # and with 8 N, which also held it nearer the target: final error 9.8 against 14.8 deg)
    force_soft_L: 8.0
    force_ref_cap: 8.0
    Qf: 0.2              # the sphere's weights (see rotate_sphere.yaml for units)
    Qp: 10000.0
    Qp_orientation: 3.0
    lead: 0.1            # one knot ahead, as rotate_sphere.yaml
  task:
    goal: angle
    target: 0.5236           # rad, 30 deg
    step: 0.03               # rad per planning step toward the target
    timeout: 60.0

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
  # the camera_pose driver's AprilTags (docs/hardware.md): two 40 mm tags flat on the lid's top
  # face, on either side of its middle, nearer the hinge than the free edge the fingers lift,
  # and two 35 mm tags on flags glued to the lid's -y side (its edge is 20 mm thick), which a
  # camera on that side sees at every opening angle: the lid turns about y, the top face away
  # from the camera. Tag frame: AprilTag's (x right, y down as printed, z into the lid); pose =
  # the tag frame in the lid's body frame [x, y, z, qx, qy, qz, qw] (the hinge at the origin,
  # the lid toward -x, its top face at z = +0.01 m, its -y side at y = -0.065 m)
  camera:
    family: tag36h11
    tags:
      - {id: 20, size: 0.04, pose: [-0.035, -0.03, 0.0105, 1.0, 0.0, 0.0, 0.0]}
      - {id: 21, size: 0.04, pose: [-0.035, 0.03, 0.0105, 1.0, 0.0, 0.0, 0.0]}
      - {id: 22, size: 0.035, pose: [-0.03, -0.0655, 0.0, -0.707107, 0.0, 0.0, 0.707107]}
      - {id: 23, size: 0.035, pose: [-0.085, -0.0655, 0.0, -0.707107, 0.0, 0.0, 0.707107]}
