# The slide-board task (paper App. G.1, Fig. 18) in simulation: the LEAP Hand slides a light
# board lying free on a table 27 cm along y with the index, middle and ring fingers (not the
# thumb), its yaw and sideways offset kept, in MuJoCo with the servos' current limit (0.18 N m
# per joint: the LEAP servos at their 350 mA goal current); the CIMPC planner (10 Hz), the
# HFMC tracker (30 Hz), the MCAP recorder and the task node, which sends the target (x, y, yaw)
# and, at the end, prints the reach summary (success: within 1 cm of the target with the yaw
# within 5 deg) and writes runs/sim_slide_board-summary.json.
#   inhand launch slide_board                          # real time, 120 s
#   inhand launch slide_board --clock lockstep         # as fast as the CPU allows
name: sim_slide_board
clock: wall
duration: 120
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.table_node:SlideBoardTask
    rate: 10
    params:
      scene: leap_slide_board
      nodes: [sim, planner, tracker]
      report: runs/sim_slide_board-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: leap_slide_board
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
      torque_limit: 0.18   # N m: the LEAP servos' current limit (drivers/mujoco_sim.py)
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: leap_slide_board}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    latency: budget
    params:
      scene: leap_slide_board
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
