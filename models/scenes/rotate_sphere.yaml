# Rotate-sphere benchmark (paper Table II; settings of the authors' public code).
# A scene = one MJCF file (loaded by MuJoCo and, through inhand.models, by Pinocchio/Coal)
# + the names the planner/tracker/drivers need + the task and planning parameters.
name: rotate_sphere
mjcf: ../mjcf/rotate_sphere.xml        # relative to this file

hand:
  fingertips: [index, middle, ring, thumb]          # contact slot order
  fingertip_geoms: [ff_tip, mf_tip, rf_tip, th_tip]
object:
  joint: ball                                       # ball | free | hinge | slide | planar | fixed
  geoms: [sphere]
env_geoms: []

# Scene variants (model-error experiments): load_scene(name, variant={...}) changes the
# object in the MJCF; keys: object_radius (m), object_mass (kg), object_friction (mu),
# params (dict of overrides of the entries below).

params:
  # CQDC / CIMPC (paper Sec. III, docs/paper.md)
  h: 0.1                 # s, planning time step
  kappa: 100.0           # log-barrier smoothing (eq. 8)
  horizon: 10            # N knots
  ddp_iterations: 2
  K_a: 200.0             # N m/rad, planning-model joint stiffness
  mass_scale: 5.0        # "unactuated mass scale" of M_u in Q
  mu: 1.0                # friction coefficient of the planning model
  phi_active: 0.1        # m, contacts active when phi <= phi_active
  gravity: [0.0, 0.0, -9.81]
  x_u_init: [0.0, 0.0, 0.0, 1.0]                   # object quaternion (x, y, z, w)
  q_init:                                          # hand joints, model order
    [0.2, 0.95, 1.0, 1.0,     # index
     0.0, 0.6, 1.0, 1.0,      # middle
     -0.2, 0.95, 1.0, 1.0,    # ring
     0.6, 1.95, 1.0, 1.0]     # thumb
  x_ref_a:                                         # finger regulation reference
    [0.1, 1.0, 1.0, 1.0,
     0.0, 0.7, 1.0, 1.0,
     -0.1, 1.0, 1.0, 1.0,
     0.6, 1.9, 1.0, 1.0]
  u_bound: 0.05          # rad, |u| per planning step (control bounds)
  weights:               # eqs. 11-14
    finger_reg: 0.03             # running, first 3/4 of the horizon
    finger_reg_last_quarter: 3.0 # running, last quarter
    finger_terminal: 3000.0
    object_rot: 50.0             # log3 orientation error, running
    object_rot_terminal: 1000.0
    control: 0.04
    joint_limits: 1000.0         # eq. 12; 0 lets the thumb stick at its upper limit in MuJoCo
    self_collision: 0.0
  beta1: 0.5             # warm-start shift (x tau)
  beta2: 0.75            # receiver-side plan shift
  hold_deg: [2.0, 5.0]   # goal hold: within 2 deg of the target the fingers regulate to where
                         # they are (no regrasp), until the error exceeds 5 deg (tuning seed 0,
                         # 4 trials: final error 0.005 rad against 0.027 without it)
  hold_gap: 0.006        # m: in the hold, a finger lifted off the planning sphere by more
                         # than this goes back to its x_ref_a posture (all four fingers hold)
  compensate_penetration: true   # a fingertip the measured state puts inside the planning
                         # sphere is taken as touching it (a smaller real object); on the
                         # nominal plant it costs nothing (100 trials, seed 1000: final error
                         # 0.0064 rad against 0.0076 without it), hence on (README)
  compensate_gap: 0.01   # m: a fingertip the tactile sensors report touching but the measured
                         # state puts outside the planning sphere by less than this is taken
                         # as touching it (a larger real object: 0.064 m sphere, 10 trials,
                         # final error 0.016 rad against 0.104); on the nominal plant it costs
                         # nothing (100 trials, seed 1000: final error 0.0066 against 0.0063
                         # rad, hold S.D. 0.0048 against 0.0055), hence on (README)
  tracker:               # HFMC MPC (eqs. 3-6, 15-24, Table III)
    K_P: 4.0
    K_D: 1.0
    K_e: 200.0
    T: 0.3
    dt: 0.03
    force_threshold: 0.5
    force_soft_k: 0.04
    force_soft_L: 2.0
    force_ref_cap: 2.0
    # the authors' weights are a per-task scale times a base magnitude (Qf 2 x 0.1,
    # Qp 50 x 200, Qp_orientation 3 x 1): the products. Qf 2 / Qp 50 let the normal-force
    # error outweigh the tangential fingertip error ~2000x: the HFMC then dropped the planned
    # finger motion to chase forces and the sphere drifted away (closed loop in MuJoCo).
    Qf: 0.2                # per N^2 of normal-force error
    Qp: 10000.0            # per m^2 of fingertip position error (tangential when in contact)
    Qp_orientation: 3.0    # per rad^2 of fingertip orientation error
    # follow the plan one knot (h) ahead of the clock: the servos lag their commands
    # (K_D/K_P = 0.25 s), and without a lead the loop turns the sphere half as fast when a
    # plan arrives at once (real time, ~20 ms solves) as when it arrives 0.1 s late (tuning
    # seed 0, 6 trials of 20 s, lockstep: task time 9.6 s at zero latency, 4.7 s at the 0.1 s
    # budget; with lead 0.1: 3.7 s and 3.5 s). controllers/references.py
    lead: 0.1
  task:                  # benchmark protocol
    goal: orientation
    timeout: 60.0
    success_error_deg: 8.0

# Hardware sensors (docs/hardware.md). tactile: the Tac3D fingertips (the tac3d driver). Each
# pose is the sensor frame in its fingertip's distal body frame: the origin on the fingertip
# sphere (12 mm) halfway between the pad's side (+x, the side the finger flexes toward) and the
# tip (+z), z outward from the pad. The serial numbers are placeholders for the sensors' own.
sensors:
  tactile:
    port: 9988
    sensors:
      - {fingertip: index, sn: AD2-0065L, pose: [0.0085, 0, 0.0352, 0, 0.3827, 0, 0.9239]}
      - {fingertip: middle, sn: AD2-0066L, pose: [0.0085, 0, 0.0352, 0, 0.3827, 0, 0.9239]}
      - {fingertip: ring, sn: AD2-0067L, pose: [0.0085, 0, 0.0352, 0, 0.3827, 0, 0.9239]}
      - {fingertip: thumb, sn: AD2-0068L, pose: [0.0085, 0, 0.0505, 0, 0.3827, 0, 0.9239]}
  # the camera_pose driver's AprilTags (drivers/tag_pose.py, docs/hardware.md): 14 flat 30 mm
  # tags around the sphere (radius 0.06 m), on the 6 faces and at the 8 corners of a cube
  # (directions 55 deg apart), each touching the sphere at its centre, 1 mm off the surface.
  # The fingertips of the grasp hide some at any orientation; with 14, 2-3 are seen at once
  # from above the palm (6 tags of 40 mm: 1.3, and 12 % of random views saw none: README).
  # Tag frame: AprilTag's (x right, y down as seen from the front, z into the sphere), the
  # image's "down" toward -z (toward -y for the +z and -z tags); pose = the tag frame in the
  # sphere's body frame [x, y, z, qx, qy, qz, qw]
  camera:
    family: tag36h11
    tags:
      - {id: 0, size: 0.03, pose: [0.061000, 0.000000, 0.000000, -0.500000, -0.500000, 0.500000, 0.500000]}  # +x
      - {id: 1, size: 0.03, pose: [0.000000, 0.061000, 0.000000, 0.000000, 0.707107, -0.707107, 0.000000]}  # +y
      - {id: 2, size: 0.03, pose: [0.000000, 0.000000, 0.061000, 1.000000, 0.000000, 0.000000, 0.000000]}  # +z
      - {id: 3, size: 0.03, pose: [-0.061000, 0.000000, 0.000000, -0.500000, 0.500000, -0.500000, 0.500000]}  # -x
      - {id: 4, size: 0.03, pose: [0.000000, -0.061000, 0.000000, -0.707107, 0.000000, 0.000000, 0.707107]}  # -y
      - {id: 5, size: 0.03, pose: [0.000000, 0.000000, -0.061000, 0.000000, 0.000000, 1.000000, 0.000000]}  # -z
      - {id: 6, size: 0.03, pose: [0.035218, 0.035218, 0.035218, -0.339851, -0.820473, 0.424708, 0.175920]}  # +x+y+z
      - {id: 7, size: 0.03, pose: [0.035218, 0.035218, -0.035218, -0.175920, -0.424708, 0.820473, 0.339851]}  # +x+y-z
      - {id: 8, size: 0.03, pose: [0.035218, -0.035218, 0.035218, -0.820473, -0.339851, 0.175920, 0.424708]}  # +x-y+z
      - {id: 9, size: 0.03, pose: [0.035218, -0.035218, -0.035218, -0.424708, -0.175920, 0.339851, 0.820473]}  # +x-y-z
      - {id: 10, size: 0.03, pose: [-0.035218, 0.035218, 0.035218, -0.339851, 0.820473, -0.424708, 0.175920]}  # -x+y+z
      - {id: 11, size: 0.03, pose: [-0.035218, 0.035218, -0.035218, -0.175920, 0.424708, -0.820473, 0.339851]}  # -x+y-z
      - {id: 12, size: 0.03, pose: [-0.035218, -0.035218, 0.035218, -0.820473, 0.339851, -0.175920, 0.424708]}  # -x-y+z
      - {id: 13, size: 0.03, pose: [-0.035218, -0.035218, -0.035218, -0.424708, 0.175920, -0.339851, 0.820473]}  # -x-y-z
