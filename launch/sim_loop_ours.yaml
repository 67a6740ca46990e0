# The closed loop in simulation (paper Sec. III, "ours"): MuJoCo (Allegro hand + sphere on a
# ball joint) -> CIMPC planner (10 Hz) -> HFMC tracker (30 Hz) -> MuJoCo, with the task node
# publishing the goal (a seeded random target within 90 deg, or task.target) and printing the
# summary (success = min orientation error < 8 deg, min/final error, time to success, rates).
#   inhand launch launch/sim_loop_ours.yaml --clock lockstep --duration 60 --set task.seed=3
#   ... --set task.target=[0,0,0.5,0.866]      # a fixed target (x, y, z, w)
#   ... --set tracker.params.mode=jsc          # joint-space control only (no force tracking)
name: sim_loop_ours
clock: wall
duration: 60
order: [task, sim, planner, tracker]
nodes:
  task:
    class: inhand.experiments.nodes:TaskNode
    rate: 10
    params:
      target: []
      seed: 0
      max_angle_deg: 90.0
      nodes: [sim, planner, tracker]
      report: ""
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params: {scene: rotate_sphere, seed: 0}
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    params: {scene: rotate_sphere}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    params: {scene: rotate_sphere, mode: hfmc}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
