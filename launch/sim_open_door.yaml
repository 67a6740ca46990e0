# The open-door task (paper Sec. C, Fig. 3) in simulation: the LEAP Hand turns a cylindrical
# door handle 180 deg about its hinge, so that its notch meets the latch, and the door is then
# pulled open, in MuJoCo; the CIMPC planner (10 Hz), the HFMC tracker (30 Hz), the MCAP
# recorder and the task node, which sends the target angle and, at the end, prints the
# summary (success: the handle below 8 deg and the door opened past 30 deg; minimum and final
# handle error, time to success; the door's max and final angle, when the latch released and
# when the door passed 30 deg) and writes runs/sim_open_door-summary.json. The scene is the
# one the LEAP hardware launch files use (launch/leap_open_door.yaml is this graph on the
# hand). The sim driver publishes the handle angle on object_state (the planner's x_u), the
# truth on object_state_true and the door on door_state_true.
# The door (the scene's sim_mjcf, models/mjcf/leap_open_door_sim.xml; the planner and the
# tracker keep the fixed plate of its mjcf): the latch releases with the handle within
# latch_deg of 180 deg; pull_delay s later the scripted wrist pulls the door open at
# pull_rate rad/s up to pull_to_deg. The simulation runs in the hand frame, so the pull is
# the door frame turning the other way about the hinge line: the door opens only as far as
# the grasp holds the handle (drivers/mujoco_door.py).
#   inhand launch open_door                            # real time, 30 s
#   inhand launch open_door --clock lockstep           # as fast as the CPU allows
#   inhand launch open_door --set 'sim.wrenches=[{t: 4, duration: 0.3, torque: [0, 0, -0.1]}]'
#                                                      # a push on the handle (Fig. 3b)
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
      door: true      # the simulation runs the door: its opening is judged too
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
      door: {latch_deg: 8, pull_delay: 0.5, pull_rate: 0.3, pull_to_deg: 60}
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
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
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
