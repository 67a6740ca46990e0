# The rotate-valve task (paper App. G.1, Fig. 10) in simulation: the Allegro hand turns a
# capsule-shaped valve about its vertical hinge, continuously, in MuJoCo; the CIMPC planner
# (10 Hz), the HFMC tracker (30 Hz), the MCAP recorder and the task node, which asks for a
# constant rotation rate (the scene's task.step per planning step: 0.785 rad/s) and, at the
# end, prints the average rotation speed and writes runs/sim_rotate_valve-summary.json.
# The sim driver publishes the valve angle on object_state (the planner's x_u), the true angle
# on object_state_true (evaluations score on it).
#   inhand launch rotate_valve                         # real time, 60 s
#   inhand launch rotate_valve --clock lockstep        # as fast as the CPU allows
#   inhand launch rotate_valve --set task.speed=0.4    # another reference rate [rad/s]
#   inhand launch rotate_valve --set planner.scene_params.horizon=4 \
#       --set tracker.scene_params.horizon=4       # N = 4 (Fig. 10; the tracker reads N-knot plans)
# Simulation only: the paper runs this task on the Allegro hand in simulation.
name: sim_rotate_valve
clock: wall
duration: 60
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.valve_node:RotateValveTask
    rate: 10
    params:
      scene: allegro_valve
      nodes: [sim, planner, tracker]
      report: runs/sim_rotate_valve-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: allegro_valve
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: allegro_valve}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    latency: budget
    params:
      scene: allegro_valve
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
