# The default run (sim_rotate_sphere.yaml) watched live in Foxglove: the same graph plus the
# `foxglove` node, foxglove-sdk's WebSocket server on 127.0.0.1:8765 (pip install
# 'inhand[foxglove]'), serving every topic and the scene (the hand's links and geometry, the
# sphere, the goal ghost, measured and planned contact forces, the plan's fingertip paths).
# In Foxglove: Open connection > Foxglove WebSocket > ws://127.0.0.1:8765, then import the
# layout docs/foxglove_layout.json (README "Foxglove").
#   inhand launch sim_rotate_sphere_foxglove
#   inhand launch sim_rotate_sphere_foxglove --set foxglove.port=8766
name: sim_rotate_sphere_foxglove
extends: sim_rotate_sphere.yaml
nodes:
  foxglove:
    class: inhand.runtime.foxglove_live:FoxgloveNode
    rate: 4           # how often it looks which channels a viewer subscribes to
    params:
      host: 127.0.0.1   # this host only; another address (0.0.0.0) exposes the run, unauthenticated
      port: 8765
    on_overrun: count
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
