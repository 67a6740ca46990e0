# DRAFT of launch/sim_rotate_sphere.yaml (the default run of `inhand launch`): Allegro hand and
# sphere in MuJoCo, CIMPC planner (10 Hz), HFMC tracker (30 Hz), MCAP recorder, and the task
# node (publishes the goal; prints the run's summary at the end and writes it as JSON).
# Schema: the docstring of runtime/launchfile.py.
#   inhand launch experiments/sim_rotate_sphere.draft.yaml --clock lockstep --duration 20
#   ... --set task.seed=3                 # another random target within 90 deg
#   ... --set task.target=[0,0,0.5,0.866]  # a fixed target (x, y, z, w)
name: sim_rotate_sphere
clock: wall
duration: 60
order: [task, sim, planner, tracker, recorder]
nodes:
  task:
    class: inhand.experiments.nodes:TaskNode
    rate: 10
    params:
      target: []              # [] = a random one from seed, within max_angle_deg of the start
      seed: 0
      max_angle_deg: 90.0
      nodes: [sim, planner, tracker]
      report: runs/sim_rotate_sphere-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: rotate_sphere
      seed: 0
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    params: {scene: rotate_sphere}   # the goal: the task node's goal topic
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    params: {scene: rotate_sphere}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
