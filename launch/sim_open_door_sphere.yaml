# The smoothing study of Fig. 11 (paper App. G.5) in closed loop: the open-door scene with the
# handle replaced by a 0.06 m sphere on its hinge (models/scenes/leap_door_sphere.yaml), turned
# continuously by the LEAP Hand in MuJoCo; the CIMPC planner (10 Hz), the HFMC tracker
# (30 Hz), the MCAP recorder and the continuous-rotation task node (the rotate-valve one: a
# constant rate, the scene's task.step per planning step, 0.785 rad/s; at the end the average
# rotation speed, written to runs/sim_open_door_sphere-summary.json). No door: the sphere
# stands on its hinge alone, in the planner's model and in the simulation. The sim driver
# publishes the sphere's angle on object_state (the planner's x_u), the truth on
# object_state_true (evaluations score on it).
#   inhand launch sim_open_door_sphere --clock lockstep
#   inhand launch sim_open_door_sphere --clock lockstep --set planner.scene_params.kappa=500 \
#       --set tracker.scene_params.kappa=500           # another smoothing (Fig. 11)
#   inhand eval open-door --handle sphere --kappa 10,50,100,500,1000   # the study
name: sim_open_door_sphere
clock: wall
duration: 20
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.valve_node:RotateValveTask
    rate: 10
    params:
      scene: leap_door_sphere
      label: door handle sphere
      nodes: [sim, planner, tracker]
      report: runs/sim_open_door_sphere-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: leap_door_sphere
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: leap_door_sphere}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    latency: budget
    params:
      scene: leap_door_sphere
      mode: hfmc
      scene_params:
        tracker:
          K_e: 2000.0   # MuJoCo's fingertip contact stiffness (see sim_rotate_sphere.yaml)
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
