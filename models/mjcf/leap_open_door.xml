<!--
  Open-door task (paper Sec. C, Fig. 3): LEAP right hand, palm facing down (-z), grasping a
  cylindrical door handle (radius 0.03 m) that turns on a hinge about its own axis (z).
  The door leaf is a fixed plate below the handle (environment). The object comes first so
  that qpos = [x_u (1, handle angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_open_door.yaml.
-->
<mujoco model="leap_open_door">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="door" type="box" size="0.15 0.15 0.01" pos="-0.027 -0.036 -0.16"
          contype="2" conaffinity="1" rgba="0.6 0.45 0.3 1"/>
    <body name="handle" pos="-0.027 -0.036 -0.1">
      <joint name="handle_hinge" type="hinge" axis="0 0 1" damping="0.01"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="1e-4 1e-4 9e-5"/>
      <geom name="handle" type="cylinder" size="0.03 0.03" contype="2" conaffinity="1"
            condim="3" friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.9"/>
      <geom name="handle_shaft" type="cylinder" size="0.008 0.015" pos="0 0 -0.045"
            contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.3 1"/>
      <geom name="handle_notch" type="box" size="0.025 0.004 0.002" pos="0.0 0 -0.0325"
            contype="0" conaffinity="0" group="2" mass="0" rgba="0.8 0.2 0.2 1"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
