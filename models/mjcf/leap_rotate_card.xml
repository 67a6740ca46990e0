<!--
  Rotate-card task (paper App. G.1, Fig. 17): LEAP right hand, palm facing down (-z), fingers
  along +x. A thin card (0.10 x 0.12 x 0.002 m, 10 g) lies free on a table, its centre under the
  middle fingertip and its long side along y, so the index and ring fingertips sit near its
  ends. The thumb is unused (folded away). The card slides on the table (x, y), turns about the
  vertical (yaw) and may lift off it (z): qpos = [x_u (4: x, y, yaw, z); x_a (16)].

  Contact: MuJoCo simulates the card's box on the table's box (friction 0.3: the table's
  priority wins over the card's 1, which is what the fingertips see). The planning model
  instead carries the card on four support points (`card_s*`: spheres of the card's half
  thickness, flush with its underside at the corners, invisible to MuJoCo), so the table's
  normal and friction forces have lever arms about the vertical (the card's frictional torque).
  Task and planning parameters: ../scenes/leap_rotate_card.yaml.
-->
<mujoco model="leap_rotate_card">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="table" type="box" size="0.2 0.2 0.01" pos="0.02 -0.037 -0.164" contype="6"
          conaffinity="1" priority="1" friction="0.3 0.005 0.0001" rgba="0.6 0.45 0.3 1"/>
    <body name="card" pos="0.026 -0.037 -0.153">
      <joint name="card_x" type="slide" axis="1 0 0" damping="0.001"/>
      <joint name="card_y" type="slide" axis="0 1 0" damping="0.001"/>
      <joint name="card_yaw" type="hinge" axis="0 0 1" damping="0.00001"/>
      <joint name="card_z" type="slide" axis="0 0 1" damping="0.001"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1.2e-5 8.3e-6 2.0e-5"/>
      <geom name="card" type="box" size="0.05 0.06 0.001" contype="2" conaffinity="5"
            condim="3" friction="1 0.005 0.0001" rgba="0.95 0.95 0.9 1"/>
      <geom name="card_s0" type="sphere" size="0.001" pos="0.047 0.057 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="card_s1" type="sphere" size="0.001" pos="-0.047 0.057 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="card_s2" type="sphere" size="0.001" pos="-0.047 -0.057 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="card_s3" type="sphere" size="0.001" pos="0.047 -0.057 0" contype="0"
            conaffinity="0" group="1"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
