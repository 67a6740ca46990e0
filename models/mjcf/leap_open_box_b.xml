<!--
  Open-box task, box B (paper Fig. 19): box A's box and lid (leap_open_box.xml), the lid
  heavier (0.08 kg) and with a rib under its free edge (3 mm deep, 1 mm high, the full width;
  1.6 mm from the fingertips at the start, the lid 2 mm) that the planning model does not know: the scene's object geom is the flat plate alone, so the
  fingertips that push the lid up from below meet an edge the planner's cube does not have.
  The object comes first: qpos = [x_u (1, lid angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_open_box_b.yaml.
-->
<mujoco model="leap_open_box_b">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="box" type="box" size="0.05 0.065 0.05" pos="0.10 -0.037 -0.175"
          contype="2" conaffinity="1" rgba="0.55 0.4 0.25 1"/>
    <body name="lid" pos="0.15 -0.037 -0.115">
      <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 1.6" damping="0.005"/>
      <inertial pos="-0.06 0 0" mass="0.08" diaginertia="0.00011533 9.8667e-05 0.00020867"/>
      <geom name="lid" type="box" size="0.06 0.065 0.01" pos="-0.06 0 0"
            contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            rgba="0.1 0.5 0.5 0.9"/>
      <geom name="lid_rib" type="box" size="0.0015 0.065 0.0005" pos="-0.1185 0 -0.0105"
            contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            rgba="0.1 0.4 0.4 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
