# The `openloop` baseline of Table II (paper App. G.6): sim_rotate_sphere.yaml without the
# low-level tracking controller. The same hand and sphere in MuJoCo, CIMPC planner (10 Hz),
# MCAP recorder and task node; the openloop node (10 Hz) sends each new plan's commanded joint
# positions straight to the hand's servos. `inhand eval rotate-sphere --method openloop` runs
# its trials from this file. Schema: runtime/launchfile.py.
#   inhand launch sim_rotate_sphere_openloop --clock lockstep
#   inhand launch sim_rotate_sphere_openloop --set openloop.command=state  # planned joints
name: sim_rotate_sphere_openloop
clock: wall
duration: 60
order: [task, sim, planner, openloop, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner kernels at start-up
nodes:
  task:
    class: inhand.tasks.task_node:TaskNode
    rate: 10
    params:
      target: []              # [] = a random one from seed, within max_angle_deg of the start
      seed: 0
      max_angle_deg: 90.0
      nodes: [sim, planner, openloop]
      report: runs/sim_rotate_sphere_openloop-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: rotate_sphere
      seed: 0
      kd: 1.0                 # hand servo damping [N m s/rad], as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: rotate_sphere}   # the goal: the task node's goal topic
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  openloop:
    class: inhand.controllers.openloop_node:OpenLoopNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: rotate_sphere, command: commanded}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
