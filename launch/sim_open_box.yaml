# The open-box task (paper App. G.1, Fig. 19), box A, in simulation: the LEAP Hand lifts the
# hinged lid of a box fixed below it to 30 deg with the index, middle and ring fingers (not the
# thumb), in MuJoCo; the CIMPC planner (10 Hz), the HFMC tracker (30 Hz), the MCAP recorder
# and the task node, which sends the target angle and, at the end, prints the reach summary
# (success: the lid within 8 deg of 30 deg; minimum and final error, time to success, whether
# it ended there) and writes runs/sim_open_box-summary.json. The scene is the one the LEAP
# hardware launch file uses (launch/leap_open_box.yaml). The sim driver publishes the lid angle
# on object_state (the planner's x_u) and the truth on object_state_true.
#   inhand launch open_box                             # real time, 30 s
#   inhand launch open_box --clock lockstep            # as fast as the CPU allows
name: sim_open_box
clock: wall
duration: 30
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.box_node:OpenBoxTask
    rate: 10
    params:
      scene: leap_open_box
      nodes: [sim, planner, tracker]
      report: runs/sim_open_box-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: leap_open_box
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: leap_open_box}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    latency: budget
    params:
      scene: leap_open_box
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
