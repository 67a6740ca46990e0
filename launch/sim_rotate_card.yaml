# The rotate-card task (paper App. G.1, Fig. 17) in simulation: the LEAP Hand turns a card lying
# free on a table by 180 deg about the vertical with the index, middle and ring fingers (not
# the thumb), its centre kept in place, in MuJoCo; the CIMPC planner (10 Hz), the HFMC tracker
# (30 Hz), the MCAP recorder and the task node, which sends the target (x, y, yaw) and, at the
# end, prints the reach summary (success: the yaw within 8 deg of the target while the centre
# is within 1 cm of it; minimum and final yaw error, centre drift, time to success) and writes
# runs/sim_rotate_card-summary.json. The sim driver publishes the card's (x, y, yaw, z) on
# object_state (the planner's x_u) and the truth on object_state_true.
#   inhand launch rotate_card                          # real time, 90 s
#   inhand launch rotate_card --clock lockstep         # as fast as the CPU allows
#   inhand launch rotate_card --set tracker.mode=jsc   # the joint-space tracker (Table III)
name: sim_rotate_card
clock: wall
duration: 90
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.table_node:RotateCardTask
    rate: 10
    params:
      scene: leap_rotate_card
      nodes: [sim, planner, tracker]
      report: runs/sim_rotate_card-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: leap_rotate_card
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: leap_rotate_card}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    latency: budget
    params:
      scene: leap_rotate_card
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
