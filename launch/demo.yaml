# The default run until the simulation lands: three real node processes on the bus.
# Schema: the docstring of runtime/launchfile.py (inhand.runtime.launchfile).
#   inhand launch --duration 10                      # this file is the default until the sim lands
#   inhand launch demo --clock lockstep --duration 5 --set sink.record=/tmp/sink.jsonl
# For tight loops on a busy machine add `realtime: true` to a node (SCHED_FIFO, if permitted).
name: demo
clock: wall            # or lockstep
duration: null         # until Ctrl-C
order: [sensor, controller, sink]
nodes:
  sensor:
    class: inhand.runtime.demo:Sensor
    rate: 60
    params: {n_joints: 16}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  controller:
    class: inhand.runtime.demo:Controller
    rate: 30
    budget: 0.02
    params: {n_joints: 16, gain: 0.2}
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  sink:
    class: inhand.runtime.demo:Sink
    rate: 30
    role: actuator
    params: {n_joints: 16}
    on_crash: stop
