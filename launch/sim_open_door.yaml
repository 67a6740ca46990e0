# The open-door task (paper Sec. C, Fig. 3) in simulation: the LEAP Hand turns a cylindrical
# door handle 180 deg about its hinge, so that its notch meets the latch, in MuJoCo; the CIMPC
# planner (10 Hz), the HFMC tracker (30 Hz), the MCAP recorder and the task node, which sends
# the target angle and, at the end, prints the reach summary (success below 8 deg, minimum
# and final error, time to success) and writes runs/sim_open_door-summary.json. The scene is
# the one the LEAP hardware launch files use. The sim driver publishes the handle angle on
# object_state (the planner's x_u) and the truth on object_state_true.
#   inhand launch open_door                            # real time, 30 s
#   inhand launch open_door --clock lockstep           # as fast as the CPU allows
#   inhand launch open_door --set 'sim.wrenches=[{t: 4, duration: 0.3, torque: [0, 0, -0.1]}]'
#                                                      # a push on the handle (Fig. 3b)
# Not modelled yet: the door leaf's own hinge (the opening after the turn); the door is fixed.
name: sim_open_door
clock: wall
duration: 30
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.door_node:OpenDoorTask
    rate: 10
    params:
      scene: leap_open_door
      nodes: [sim, planner, tracker]
      report: runs/sim_open_door-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    params:
      scene: leap_open_door
      seed: 0
      kd: 1.0     # servo damping = the tracker model's K_D, as in sim_rotate_sphere.yaml
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: leap_open_door}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    latency: budget
    params:
      scene: leap_open_door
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
