# The open-box task (paper App. G.1, Fig. 19) on the real LEAP Hand: the graph of
# sim_open_box.yaml with the leap driver (joint_state, joint_command; see leap_hardware.yaml
# and README "LEAP Hand hardware") in place of the simulation. Same task, planner, tracker and
# recorder. Mount the box so that its lid matches models/mjcf/leap_open_box.xml in the hand
# frame.
# NOT RUNNABLE YET: the lid angle (object_state, the planner's x_u) and the fingertip forces
# (tactile) come from a sensor driver that does not exist yet (an encoder on the lid's hinge,
# fingertip tactile sensors). Add it as a node that publishes object_state and tactile; until
# then `inhand graph leap_open_box` reports object_state as read by the planner and the task
# but produced by no node (exit 2), and the tracker, without tactile, runs in JSC.
#   inhand graph leap_open_box
#   inhand launch leap_open_box --set leap.port=/dev/ttyUSB0 --duration 60   # once it is added
name: leap_open_box
clock: wall                         # hardware runs in real time only
duration: 60
order: [task, leap, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.box_node:OpenBoxTask
    rate: 10
    params:
      scene: leap_open_box
      nodes: [leap, planner, tracker]
      report: runs/leap_open_box-summary.json
  leap:
    driver: leap
    rate: 100                       # joint_state at 100 Hz; commands arrive at 30 Hz
    role: actuator
    params:
      port: /dev/ttyUSB0            # or /dev/serial/by-id/usb-FTDI_...
      baud: 4000000
      scene: leap_open_box          # joint limits and motor_ids
      goal_current: 350             # mA; the LEAP Hand API uses 350 (lite) to 500
      latency_timer_ms: 16.0        # reply timeout allowance; 4.0 once the FTDI timer is 1 ms
      command_period: 0.0333
      hold_time: 1.0                # safe stop: hold this long, then torque off
    on_overrun: warn
    on_crash: stop                  # a hardware driver is never restarted blindly
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    params: {scene: leap_open_box}
    on_overrun: warn
    on_crash: stop
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    params: {scene: leap_open_box, mode: hfmc}   # the scene's K_e: the hardware's 200
    on_overrun: warn
    on_crash: stop
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
