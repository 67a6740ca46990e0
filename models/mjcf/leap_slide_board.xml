<!--
  Slide-board task (paper App. G.1, Fig. 18): LEAP right hand, palm facing down (-z), fingers
  along +x. A light board (foam core: 0.12 x 0.44 x 0.012 m, 25 g) lies free on a table, its
  long side along y under the index, middle and ring fingertips, its centre 13.5 cm to the
  ring side of the middle fingertip; the fingers slide it 27 cm along +y (its centre ends as far
  to the index side), so they stay on it all the way. The thumb is unused (folded away). The
  board slides on the table (x, y), turns about the vertical (yaw) and may lift off (z):
  qpos = [x_u (4: x, y, yaw, z); x_a (16)].

  Contact: MuJoCo simulates the board's box on the table's box (friction 0.3: the table's
  priority wins over the board's 1, which the fingertips see). The planning model carries the
  board on six support points (`board_s*`: spheres of its half thickness, flush with its
  underside at the corners and the middle of its long sides, invisible to MuJoCo).
  Task and planning parameters: ../scenes/leap_slide_board.yaml.
-->
<mujoco model="leap_slide_board">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="table" type="box" size="0.2 0.45 0.01" pos="0.02 -0.037 -0.1736" contype="6"
          conaffinity="1" priority="1" friction="0.3 0.005 0.0001" rgba="0.6 0.45 0.3 1"/>
    <body name="board" pos="0.026 -0.172 -0.1576">
      <joint name="board_x" type="slide" axis="1 0 0" damping="0.001"/>
      <joint name="board_y" type="slide" axis="0 1 0" damping="0.001"/>
      <joint name="board_yaw" type="hinge" axis="0 0 1" damping="0.00001"/>
      <joint name="board_z" type="slide" axis="0 0 1" damping="0.001"/>
      <inertial pos="0 0 0" mass="0.025" diaginertia="4.0e-4 3.0e-5 4.3e-4"/>
      <geom name="board" type="box" size="0.06 0.22 0.006" contype="2" conaffinity="5"
            condim="3" friction="1 0.005 0.0001" rgba="0.95 0.95 0.9 1"/>
      <geom name="board_s0" type="sphere" size="0.006" pos="0.054 0.214 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="board_s1" type="sphere" size="0.006" pos="-0.054 0.214 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="board_s2" type="sphere" size="0.006" pos="-0.054 0 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="board_s3" type="sphere" size="0.006" pos="-0.054 -0.214 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="board_s4" type="sphere" size="0.006" pos="0.054 -0.214 0" contype="0"
            conaffinity="0" group="1"/>
      <geom name="board_s5" type="sphere" size="0.006" pos="0.054 0 0" contype="0"
            conaffinity="0" group="1"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
