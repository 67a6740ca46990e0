<!--
  Open-box task, box C (paper Fig. 19): box A's box and lid (leap_open_box.xml), the lid
  lacquered: its friction is 0.5 in the simulation (priority 1, so it is the contact's),
  while the planning model keeps mu = 1 (the scene's params.mu): the fingers that lift the
  free edge by friction get half the grip the planner counts on.
  The object comes first: qpos = [x_u (1, lid angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_open_box_c.yaml.
-->
<mujoco model="leap_open_box_c">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="box" type="box" size="0.05 0.065 0.05" pos="0.10 -0.037 -0.175"
          contype="2" conaffinity="1" rgba="0.55 0.4 0.25 1"/>
    <body name="lid" pos="0.15 -0.037 -0.115">
      <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 1.6" damping="0.005"/>
      <inertial pos="-0.06 0 0" mass="0.05" diaginertia="7.2083e-05 6.1667e-05 0.00013042"/>
      <geom name="lid" type="box" size="0.06 0.065 0.01" pos="-0.06 0 0" priority="1"
            contype="2" conaffinity="1" condim="3" friction="0.5 0.005 0.0001"
            rgba="0.2 0.3 0.6 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
