# The default run (sim_rotate_sphere.yaml) watched live in Foxglove: the same graph, its recorder
# also serving everything it writes over foxglove-sdk's WebSocket server on 127.0.0.1:8765
# (pip install 'inhand[foxglove]'): every topic and the scene (the hand's links and geometry,
# the sphere, the goal ghost, measured and planned contact forces, the plan's fingertip paths).
# The same on any launch file: --set recorder.foxglove=true. In Foxglove: Open connection >
# Foxglove WebSocket > ws://127.0.0.1:8765, then import docs/foxglove_layout.json (README
# "Foxglove").
#   inhand launch sim_rotate_sphere_foxglove
#   inhand launch sim_rotate_sphere_foxglove --set recorder.foxglove_port=8766
name: sim_rotate_sphere_foxglove
extends: sim_rotate_sphere.yaml
nodes:
  recorder:
    params:
      foxglove: true
      foxglove_host: 127.0.0.1   # this host only; another address (0.0.0.0) exposes the run,
                                 # unauthenticated
      foxglove_port: 8765
