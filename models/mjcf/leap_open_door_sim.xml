<!--
  Open-door task (paper Sec. C, Fig. 3), simulation only: leap_open_door.xml with the door on
  its own hinge, its latch and the scripted wrist that pulls it open. The planner, the tracker,
  Pinocchio and Coal keep leap_open_door.xml (the scene's `mjcf:`); the MuJoCo driver runs
  this file (the scene's `sim_mjcf:`). At the closed state every geom the planning model has
  (hand, fingertips, handle, the plate `door`) is where it is there, with the same names.

  The door: the body `door_frame` has its origin on the door's hinge line, at the plate's edge
  x = -0.177 (0.15 m from the handle axis), along -y, in the plate's mid-plane. Its child
  `door_leaf` turns on `door_hinge` (0 = closed, 110 deg open; damping and a weak closing
  spring, a door closer) and carries the plate and the handle (with `handle_hinge`). Opening
  (door_hinge > 0) lifts the handle along an arc toward the palm (+z). Frame, leaf and handle
  are gravity-compensated: the door's weight plays no part. The latch is the equality `latch`
  (door_hinge = 0 while active): the driver releases it when the handle is at its target.
  The door frame has no collision geometry. It turns about the same line on `door_pull`,
  driven by the stiff servo `door_pull` (ctrl 0 = at rest: without the driver's door script it
  stays closed). It is a jointed body, not a mocap body: MuJoCo gives a mocap body no
  velocity, so a leaf carried by a moving mocap frame is teleported step by step, and the
  fingertips' friction (a velocity constraint) cannot hold it; the handle slides through a
  20 N grasp.

  The hand frame: the MJCF world stays the hand frame, as in every scene. The wrist pulling
  the door open about its hinge line is simulated as the door frame turning the other way
  about that same line (the line is invariant): the relative motion of hand, leaf and frame
  is the same, so the hand frame, every sensor reading and the planner's model stay as they
  are. The leaf stays in front of the hand only if the grasp holds it; if the grasp slips, the
  frame drags the leaf (and the handle) away. The one difference: gravity on the fingers and
  the handle stays fixed in the hand frame, while a real wrist following the door would turn
  it. qpos = [door_pull, door_hinge, handle_hinge, 16 hand joints]: x = [handle angle; hand
  joints] is mapped by name (inhand.models.Scene.sim_qpos_index).
-->
<mujoco model="leap_open_door_sim">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <body name="door_frame" pos="-0.177 -0.036 -0.16" gravcomp="1">
      <joint name="door_pull" type="hinge" axis="0 1 0" range="0 1.9199" armature="1"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <body name="door_leaf" gravcomp="1">
        <joint name="door_hinge" type="hinge" axis="0 -1 0" range="0 1.9199" damping="0.05"
               stiffness="0.05" springref="0"/>
        <inertial pos="0.15 0 0" mass="1.0" diaginertia="0.0075 0.0075 0.015"/>
        <geom name="door" type="box" size="0.15 0.15 0.01" pos="0.15 0 0"
              contype="2" conaffinity="1" mass="0" rgba="0.6 0.45 0.3 1"/>
        <body name="handle" pos="0.15 0 0.06" gravcomp="1">
          <joint name="handle_hinge" type="hinge" axis="0 0 1" damping="0.01"/>
          <inertial pos="0 0 0" mass="0.2" diaginertia="1e-4 1e-4 9e-5"/>
          <geom name="handle" type="cylinder" size="0.03 0.03" contype="2" conaffinity="1"
                condim="3" friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.9"/>
          <geom name="handle_shaft" type="cylinder" size="0.008 0.015" pos="0 0 -0.045"
                contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.3 1"/>
          <geom name="handle_notch" type="box" size="0.025 0.004 0.002" pos="0.0 0 -0.0325"
                contype="0" conaffinity="0" group="2" mass="0" rgba="0.8 0.2 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="latch" joint1="door_hinge" polycoef="0 0 0 0 0"/>
  </equality>

  <actuator>
    <!-- the wrist's pull about the hinge line, a stiff servo (the arm; lag ~1 deg at 0.3 rad/s) -->
    <position name="door_pull" joint="door_pull" kp="1000" kv="60"/>
  </actuator>

  <include file="leap_right.xml"/>
</mujoco>
