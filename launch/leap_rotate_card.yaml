# The rotate-card task (paper App. G.1, Fig. 17) on the real LEAP Hand: the graph of
# sim_rotate_card.yaml with the leap driver (joint_state, joint_command; see leap_hardware.yaml
# and README "LEAP Hand hardware") in place of the simulation. Same task, planner, tracker and
# recorder. Lay the card on a table under the fingertips as models/mjcf/leap_rotate_card.xml
# places it in the hand frame.
# NOT RUNNABLE YET: the card's pose (object_state: x, y, yaw, z, the planner's x_u) and the
# fingertip forces (tactile) come from sensor drivers that do not exist yet (a camera with an
# AprilTag on the card, fingertip tactile sensors: the sensor issue).
# Until then `inhand graph leap_rotate_card` reports object_state as read by the planner and the
# task but produced by no node (exit 2).
#   inhand graph leap_rotate_card
#   inhand launch leap_rotate_card --set leap.port=/dev/ttyUSB0 --duration 120   # once they exist
name: leap_rotate_card
clock: wall                         # hardware runs in real time only
duration: 120
order: [task, leap, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.table_node:RotateCardTask
    rate: 10
    params:
      scene: leap_rotate_card
      nodes: [leap, planner, tracker]
      report: runs/leap_rotate_card-summary.json
  leap:
    driver: leap
    rate: 100                       # joint_state at 100 Hz; commands arrive at 30 Hz
    role: actuator
    params:
      port: /dev/ttyUSB0            # or /dev/serial/by-id/usb-FTDI_...
      baud: 4000000
      scene: leap_rotate_card          # joint limits and motor_ids
      goal_current: 350             # mA; the LEAP Hand API uses 350 (lite) to 500
      latency_timer_ms: 16.0        # reply timeout allowance; 4.0 once the FTDI timer is 1 ms
      command_period: 0.0333
      hold_time: 1.0                # safe stop: hold this long, then torque off
    on_overrun: warn
    on_crash: stop                  # a hardware driver is never restarted blindly
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    params: {scene: leap_rotate_card}
    on_overrun: warn
    on_crash: stop
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    params: {scene: leap_rotate_card, mode: hfmc}   # the scene's K_e: the hardware's 200
    on_overrun: warn
    on_crash: stop
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
