# Open door with wrist movement (paper App. G.1) in simulation: sim_open_door.yaml with the
# hand on a wrist (models/scenes/leap_open_door_wrist.yaml: three slides and a roll about the
# handle's x axis, planned with the fingers, n_x = 21). Everything else is the door's: the
# latch, the scripted pull once the handle is at 180 deg, the summary.
#   inhand launch open_door_wrist --clock lockstep
#   inhand eval open-door --wrist --fingers index+middle+thumb    # the paper's three fingers
extends: sim_open_door.yaml
name: sim_open_door_wrist
nodes:
  task:
    params: {scene: leap_open_door_wrist, report: runs/sim_open_door_wrist-summary.json}
  sim:
    params: {scene: leap_open_door_wrist}
  planner:
    params: {scene: leap_open_door_wrist}
  tracker:
    params: {scene: leap_open_door_wrist}
