<!--
  The smoothing study of Fig. 11 (paper App. G.5): the open-door scene with the door handle
  replaced by a sphere of radius 0.06 m on the same vertical hinge, without the door plate.
  The sphere's centre is 0.06 m below the handle's, so that the fingertips of the door grasp
  (the same q_init) hold its upper cap, each within 1 mm of it. The object comes first: qpos = [x_u (1, sphere yaw angle); x_a (16)].
  Task and planning parameters: ../scenes/leap_door_sphere.yaml.
-->
<mujoco model="leap_door_sphere">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <body name="ball" pos="-0.027 -0.036 -0.160">
      <joint name="ball_hinge" type="hinge" axis="0 0 1" damping="0.01"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="2.9e-4 2.9e-4 2.9e-4"/>
      <geom name="ball" type="sphere" size="0.06" contype="2" conaffinity="1" condim="3"
            friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.9"/>
    </body>
  </worldbody>

  <include file="leap_right.xml"/>
</mujoco>
