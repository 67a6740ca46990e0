# leap_hardware.yaml without any hardware: the same nodes, drivers and settings (but the
# tracker's contact stiffness, the simulated fingertips' instead of the Tac3D pads'), against a
# simulated LEAP Hand behind the servo protocol (the world node, plugin leap_twin: MuJoCo
# moves the 16 emulated XC330s the real leap driver talks to over a pty), Tac3D frames on UDP
# from the simulated fingertip contacts (the real tac3d driver reads them through PyTac3D) and
# a rendered camera (camera_pose renders the tagged handle from the simulation's truth and
# reads it through pyrealsense2's software device and the AprilTag detector). Only the
# camera's renderer reads the truth; scored runs read it from the log.
#   inhand launch leap_hardware_emulated --duration 20
#   inhand launch leap_hardware_emulated --set "world.schedule=[{at: 3, silence: 5}]"
extends: leap_hardware.yaml
name: leap_hardware_emulated
duration: 20
order: [world, task, leap, camera, tactile, planner, tracker, recorder]
nodes:
  world:
    driver: leap_twin             # exposes its servos as /tmp/inhand-<run id>-leap.pty
    params:
      scene: leap_open_door
      tac3d: {offset: [0.05, -0.03, 0.12]}   # N: a zero error the tac3d driver's zeroing removes
    on_crash: stop
  task:
    params:
      nodes: [world, leap, camera, tactile, planner, tracker]
      report: runs/leap_hardware_emulated-summary.json
  leap:
    params: {port: emulator}
  camera:
    params: {device: rendered}
  tracker:
    params:
      scene_params:
        tracker:
          # the fingertips here are MuJoCo's contacts, ten times stiffer than the Tac3D pads the
          # scene's K_e 200 is for (sim_open_door.yaml, evals/grasp.py SIM_K_E). With 200 the
          # tracker over-pushes (median fingertip force ~9 N against a 2 N reference), the
          # servos' current limit saturates and the grasp turns the handle backward at start-up,
          # 20-80 deg in 6 of 8 runs (issue #15)
          K_e: 2000.0
