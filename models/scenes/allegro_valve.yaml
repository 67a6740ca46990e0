# Rotate-valve task (paper Sec. V; settings of the authors' public code): Allegro Hand turns a
# bar-shaped valve about its vertical hinge. A scene of its own: new files, no new code.
name: allegro_valve
mjcf: ../mjcf/allegro_valve.xml

hand:
  fingertips: [index, middle, ring, thumb]
  fingertip_geoms: [ff_tip, mf_tip, rf_tip, th_tip]
object:
  joint: hinge
  geoms: [valve]
env_geoms: []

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
  x_u_init: [0.0]                                  # valve angle (rad)
  q_init:                      # every fingertip 1 mm from the valve (a grasp)
    [0.0, 1.099, 0.77, 0.70,
     0.0, 1.125, 0.77, 0.70,
     0.0, 1.099, 0.77, 0.70,
     1.05, 1.1, 0.82, 0.78]
  x_ref_a:
    [0.0, 0.97, 0.77, 0.70,
     0.0, 0.97, 0.77, 0.70,
     0.0, 0.97, 0.77, 0.70,
     1.05, 1.3, 0.82, 0.78]
  u_bound: 0.08
  weights:
    finger_reg: 0.1
    finger_reg_last_quarter: 0.1
    finger_terminal: 500.0
    object_pos: 10.0             # valve angle error, running
    object_pos_terminal: 100.0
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
    Qf: 0.2              # placeholder: the sphere's weights (see rotate_sphere.yaml for units)
    Qp: 10000.0
    Qp_orientation: 3.0
    # the plan followed one knot ahead of the clock, as in rotate_sphere.yaml (tuning seed 0,
    # 4 trials of 30 s, lockstep: valve: 0.389 -> 0.593 rad/s at zero latency, 0.501 -> 0.578 at the budget)
    lead: 0.1
  task:
    goal: angle
    step: 0.0785                 # rad per planning step (continuous rotation)
    timeout: 60.0
