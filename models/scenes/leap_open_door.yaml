# Open-door task (paper Sec. C, Fig. 3): LEAP Hand turns a cylindrical door handle 180 deg
# about its axis (a hinge), so the notch lines up with the latch.
# The planner and the tracker model the door as a fixed plate (mjcf); the simulation runs the
# door on its own hinge with its latch, turned by a servoed door frame (sim_mjcf;
# qpos = [door_pull, door_hinge, handle_hinge, hand]).
name: leap_open_door
mjcf: ../mjcf/leap_open_door.xml
sim_mjcf: ../mjcf/leap_open_door_sim.xml

hand:
  fingertips: [index, middle, ring, thumb]
  fingertip_geoms: [if_tip, mf_tip, rf_tip, th_tip]
object:
  joint: hinge
  geoms: [handle]
env_geoms: [door]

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
  # motor ID of each model joint (model order: flexion before side in each finger, because
  # the side joint follows the flexion joint in the LEAP chain); hardware = model + pi
  motor_ids: [1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15]
  x_u_init: [0.0]                                  # handle angle (rad)
  q_init:                                          # model order (see motor_ids)
    [0.66, 0.67, 1.30, 0.77,    # index: flex, side, pip, dip
     0.38, 0.0, 1.03, 1.05,     # middle
     0.74, -0.82, 1.33, 0.67,   # ring
     0.67, 1.33, 0.77, 1.40]    # thumb
  x_ref_a:
    [0.66, 0.67, 1.30, 0.77,
     0.38, 0.0, 1.03, 1.05,
     0.74, -0.82, 1.33, 0.67,
     0.67, 1.33, 0.77, 1.40]
  u_bound: 0.08
  weights:
    finger_reg: 0.1
    finger_reg_last_quarter: 0.1
    finger_terminal: 500.0
    object_pos: 10.0             # handle angle error, running
    object_pos_terminal: 100.0
    control: 0.04
    joint_limits: 0.0
    self_collision: 0.0
  beta1: 0.5
  beta2: 0.75
  hold_deg: [2.0, 5.0]   # goal hold at the 180 deg target, as the sphere's (rotate_sphere.yaml)
  hold_gap: 0.006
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
    # the plan followed one knot ahead of the clock, as in rotate_sphere.yaml (tuning seed 0,
    # 4 trials of 30 s, lockstep: door: 180 deg reached after 14.3 -> 7.7 s at zero latency)
    lead: 0.1
  task:
    goal: angle
    target: 3.14159          # rad, 180 deg
    step: 0.0785             # rad per planning step toward the target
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
      - {fingertip: thumb, sn: AD2-0068L, pose: [-0.0085, -0.0585, -0.0145, 0.5, -0.5, 0, 0.7071]}
  # the camera_pose driver's AprilTags (drivers/tag_pose.py, docs/hardware.md): eight flat
  # 18 mm tags around the handle's side (a cylinder of radius 0.03 m on its hinge, axis z),
  # one every 45 deg of azimuth from +x, each 3 mm off the surface at its vertical centre
  # line. The fingertips hide the handle's side but for a gap of about 40 deg toward a side
  # camera: eight tags keep one in it at every handle angle (four 30 mm ones left half the
  # turn unseen). Tag frame: AprilTag's (x right, y down = -z as seen from the front, z into
  # the handle); pose = the tag frame in the handle's body frame [x, y, z, qx, qy, qz, qw]
  camera:
    family: tag36h11
    tags:
      - {id: 0, size: 0.018, pose: [0.033000, 0.000000, 0.0, -0.500000, -0.500000, 0.500000, 0.500000]}
      - {id: 1, size: 0.018, pose: [0.023335, 0.023335, 0.0, -0.270598, -0.653281, 0.653281, 0.270598]}
      - {id: 2, size: 0.018, pose: [0.000000, 0.033000, 0.0, 0.000000, -0.707107, 0.707107, 0.000000]}
      - {id: 3, size: 0.018, pose: [-0.023335, 0.023335, 0.0, -0.270598, 0.653281, -0.653281, 0.270598]}
      - {id: 4, size: 0.018, pose: [-0.033000, 0.000000, 0.0, -0.500000, 0.500000, -0.500000, 0.500000]}
      - {id: 5, size: 0.018, pose: [-0.023335, -0.023335, 0.0, -0.653281, 0.270598, -0.270598, 0.653281]}
      - {id: 6, size: 0.018, pose: [0.000000, -0.033000, 0.0, -0.707107, 0.000000, 0.000000, 0.707107]}
      - {id: 7, size: 0.018, pose: [0.023335, -0.023335, 0.0, -0.653281, -0.270598, 0.270598, 0.653281]}
