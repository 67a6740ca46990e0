<!--
  Open-box task (paper App. G.1, Fig. 19), box A: LEAP right hand, palm facing down (-z),
  fingers along +x. A box is fixed below the fingers; its lid (a 0.12 x 0.13 x 0.02 m plate)
  turns on a hinge along y at the far edge (x = 0.15), so that a positive angle lifts the free
  edge (x = 0.03) toward the palm. In the initial pose the index, middle and ring fingertips
  sit 2 mm in front of the lid's front face; the thumb is folded away. The fingers lift the
  free edge by friction on that face, then one of them pushes it up from below.
  The object comes first: qpos = [x_u (1, lid angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_open_box.yaml.
-->
<mujoco model="leap_open_box">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="box" type="box" size="0.05 0.065 0.05" pos="0.10 -0.037 -0.175"
          contype="2" conaffinity="1" rgba="0.55 0.4 0.25 1"/>
    <body name="lid" pos="0.15 -0.037 -0.115">
      <joint name="lid_hinge" type="hinge" axis="0 1 0" range="0 1.6" damping="0.005"/>
      <inertial pos="-0.06 0 0" mass="0.05" diaginertia="7.208333333333336e-05 6.166666666666667e-05 0.00013041666666666667"/>
      <geom name="lid" type="box" size="0.06 0.065 0.01" pos="-0.06 0 0"
            contype="2" conaffinity="1" condim="3" friction="1 0.005 0.0001"
            rgba="0.1 0.5 0.5 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
