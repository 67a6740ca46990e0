# The default run of `inhand launch`: the rotate-sphere task (paper Sec. III) with the Allegro
# hand and a sphere in MuJoCo, the CIMPC planner (10 Hz), the tracker (30 Hz), the MCAP
# recorder (runs/), and the task node: it publishes the goal and, at the end, prints the run's
# summary (success, min/final orientation error, time to success, per-node rates and overruns)
# and writes it to runs/sim_rotate_sphere-summary.json. Schema: runtime/launchfile.py.
#   inhand launch                                   # real time, 60 s
#   inhand launch --clock lockstep                  # as fast as the CPU allows, reproducible
#   inhand launch --set task.seed=3                 # another random target within 90 deg
#   inhand launch --set task.target=[0,0,0.5,0.866] # a fixed target (x, y, z, w)
#   inhand launch --set tracker.mode=jsc            # joint-space tracking instead of HFMC
# Measured with these settings (`inhand eval rotate-sphere --trials 100 --seed 1000`: lockstep,
# latency budget; 2026-12-24): 100/100 below 8 deg, after 3.84 s on average; final error
# 0.29 deg mean, error S.D. over each trial's second half 0.0032 rad, contact breaks after
# success 0.48 /s (0.13 /s in that second half), lift-offs 0.08 /s.
name: sim_rotate_sphere
clock: wall
duration: 60
order: [task, sim, planner, tracker, recorder]
startup_timeout: 300  # a fresh checkout compiles the planner and tracker kernels at start-up
nodes:
  task:
    class: inhand.tasks.task_node:TaskNode
    rate: 10
    params:
      target: []              # [] = a random one from seed, within max_angle_deg of the start
      seed: 0
      max_angle_deg: 90.0
      nodes: [sim, planner, tracker]
      report: runs/sim_rotate_sphere-summary.json
  sim:
    driver: mujoco
    rate: 60
    role: actuator
    # real-time priority (SCHED_FIFO 10) for the sim and the tracker, the loop from a joint
    # state to its command; a warning, and a normal run, where the user may not have it. The
    # tracker's sensor-to-command p99 on this 2-core machine, quiet, 20 s runs: 4.5 / 4.3 ms
    # with it, 5.1 / 5.2 ms without (`inhand info`; README "Latency")
    realtime: true
    params:
      scene: rotate_sphere
      seed: 0
      # hand servo damping [N m s/rad] = the tracker model's K_D (the paper's K_D = I); the
      # MJCF's kv 0.1 makes the simulated hand 10x faster than the model the tracker predicts
      # with: same success, but 2.7x the joint acceleration (0.87 vs 0.33 rad/s^2)
      kd: 1.0
    on_crash: stop
  planner:
    class: inhand.planners.planner_node:PlannerNode
    rate: 10
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params: {scene: rotate_sphere}   # the goal: the task node's goal topic
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  tracker:
    class: inhand.controllers.tracker_node:TrackerNode
    rate: 30
    trigger: joint_state   # wall clock: steps when the sim's joint_state arrives (runtime/node.py)
    realtime: true         # as the sim's
    latency: budget   # lockstep: its output is seen one budget after its tick, as in real time
    params:
      scene: rotate_sphere
      mode: hfmc
      scene_params:
        tracker:
          # MuJoCo's fingertip contacts are stiffer than the hardware's (the scene's K_e 200
          # is the paper's LEAP value): pushing the fingers of a grasp here fits eq. (4) best
          # with 1500-2000 N/m (evals/grasp.py, SIM_K_E). With 200 the tracker over-pushes:
          # the normal force ripples (RMS 0.5 N against 0.3 N) and contacts chatter
          K_e: 2000.0
          # eq. (24) k: twice the authors' 0.04, a firmer grip at the same planned force (hold
          # reference ~1.5 N instead of ~0.9 N; tuning seed 0: lift-offs after success 0.13/s
          # instead of 0.42/s)
          force_soft_k: 0.08
          # eq. (6) control weight on the command rate: 5x MpcParams' 0.02, the value of the
          # grasp eval (evals/grasp.py GRASP_Q_U). With 0.02 each force error (and a tactile
          # sample that catches a one-step contact flicker, read as 0 N) moves the fingers in
          # 30 Hz jumps; a pressed fingertip then slides on the sphere, and a sliding MuJoCo
          # contact chatters (um gaps for single 2 ms steps): most contact breaks after success
          # were these. Tuning seed 0, 6 trials of 60 s: breaks 0.44/s against 0.88/s,
          # lift-offs 0.05/s against 0.11/s, hold S.D. 0.0033 against 0.0039 rad, final error
          # 0.0045 against 0.0048 rad, but task time 3.91 against 3.71 s (12 trials of 20 s:
          # 3.57 against 3.33 s). Evaluation seed 1000, 100 trials: breaks 0.52 against
          # 0.93 /s, hold S.D. 0.0034 against 0.0049 rad, task time 3.92 against 3.72 s (README)
          Qu: 0.1
    on_overrun: warn
    on_crash: {action: restart, max_restarts: 3, backoff: 0.5}
  recorder:
    class: inhand.runtime.recorder:RecorderNode
    rate: 2
    params: {dir: runs}
    on_crash: stop
