<!--
  Rotate-sphere benchmark (paper Table II): Allegro right hand, a sphere of radius 0.06 m and
  mass 1 kg on a ball joint (rotation only) centred at (-0.06, 0, 0.072) in the hand frame,
  mu = 1. The object comes first so that qpos = [x_u (4, ball quaternion); x_a (16)].
  Task and planning parameters: ../scenes/rotate_sphere.yaml.
-->
<mujoco model="rotate_sphere">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <body name="sphere" pos="-0.06 0 0.072">
      <joint name="sphere_ball" type="ball" damping="0.002"/>
      <!-- uniform solid sphere: I = 2/5 m r^2 -->
      <inertial pos="0 0 0" mass="1" diaginertia="0.00144 0.00144 0.00144"/>
      <geom name="sphere" type="sphere" size="0.06" contype="2" conaffinity="1" condim="3"
            friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.8"/>
      <geom name="sphere_mark" type="capsule" fromto="0 0 0 0 0 0.06" size="0.004"
            contype="0" conaffinity="0" group="2" mass="0" rgba="0 0 1 1"/>
    </body>
  </worldbody>

  <include file="allegro_right.xml"/>
</mujoco>
