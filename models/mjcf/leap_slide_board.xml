<!--
  Slide-board task (paper Sec. V): LEAP right hand, palm down (-z), fingertips on a thin board
  that slides and turns on a table (planar object: slide x, slide y, hinge z). Table friction
  is modelled by the board joints' frictionloss and damping (the joints carry the board's
  weight, so there is no board-table contact). The object comes first:
  qpos = [x_u (3: x, y, yaw); x_a (16)]. Parameters: ../scenes/leap_slide_board.yaml.
-->
<mujoco model="leap_slide_board">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <geom name="table" type="box" size="0.2 0.2 0.01" pos="0 -0.035 -0.17" contype="2"
          conaffinity="1" rgba="0.6 0.45 0.3 1"/>
    <body name="board" pos="-0.005 -0.035 -0.155">
      <joint name="board_x" type="slide" axis="1 0 0" damping="0.5" frictionloss="0.05"/>
      <joint name="board_y" type="slide" axis="0 1 0" damping="0.5" frictionloss="0.05"/>
      <joint name="board_yaw" type="hinge" axis="0 0 1" damping="0.005" frictionloss="0.002"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="3.3e-4 2.1e-4 5.4e-4"/>
      <geom name="board" type="box" size="0.08 0.1 0.005" contype="2" conaffinity="1"
            condim="3" friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
