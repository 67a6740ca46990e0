<!--
  Rotate-valve task (paper Sec. V, App. G.1): Allegro right hand, palm up, turning a
  capsule-shaped valve (radius 0.02 m, 0.16 m between the cap centres, lying along y at angle
  0) on a hinge about the vertical axis (z) at (-0.08, 0, 0.125) in the hand frame. The valve
  sits just above the fingertips of the initial grasp: a fingertip pushes its side or its
  underside, and a finger steps under it to regrasp, as in the paper's finger gaits. (At
  0.11 m, the height of the bar's centre line at the fingertips, every fingertip lies in the
  valve's sweep: the fingers cannot pass it and the planner stalls near 1.2 rad.)
  The object comes first: qpos = [x_u (1, valve angle); x_a (16)].
  Task and planning parameters: ../scenes/allegro_valve.yaml.
-->
<mujoco model="allegro_valve">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>

  <worldbody>
    <light pos="0 0 0.6" dir="0 0 -1" directional="true"/>
    <body name="valve" pos="-0.08 0 0.125">
      <joint name="valve_hinge" type="hinge" axis="0 0 1" damping="0.01"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="7e-4 5e-5 7e-4"/>
      <geom name="valve" type="capsule" fromto="0 -0.08 0 0 0.08 0" size="0.02" contype="2" conaffinity="1"
            condim="3" friction="1 0.005 0.0001" rgba="0.1 0.5 0.5 0.9"/>
      <geom name="valve_stem" type="cylinder" size="0.006 0.05" pos="0 0 0.07" contype="0"
            conaffinity="0" mass="0" rgba="0.3 0.3 0.3 1"/>
    </body>
  </worldbody>

  <include file="allegro_right.xml"/>
</mujoco>
