<!--
  Open-box task, box D (paper Fig. 19: "the lid is heavy and requires the largest fingertip
  movement"): a deeper box (0.16 m) whose lid (0.18 x 0.13 x 0.02 m, 0.15 kg) turns on a
  hinge at x = 0.21, so its free edge travels 1.5 times box A's arc for the same angle. The
  front (the 2 cm overhang at x = 0.03 .. 0.05) is box A's, so the hand starts as there.
  The object comes first: qpos = [x_u (1, lid angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_open_box_d.yaml.
-->
<mujoco model="leap_open_box_d">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="box" type="box" size="0.08 0.065 0.05" pos="0.13 -0.037 -0.175"
          contype="2" conaffinity="1" rgba="0.55 0.4 0.25 1"/>
    <body name="lid" pos="0.21 -0.037 -0.115">
      <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 1.6" damping="0.005"/>
      <inertial pos="-0.09 0 0" mass="0.15" diaginertia="0.00021625 0.00041 0.00061625"/>
      <geom name="lid" type="box" size="0.09 0.065 0.01" pos="-0.09 0 0"
            contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            rgba="0.5 0.3 0.1 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
