<!--
  Allegro Hand (Wonik Robotics), right hand, 16 DoF. Written for inhand from public numbers
  (joint origins, axes and limits as in mujoco_menagerie `wonik_allegro`; fingertip sphere
  centres and the thumb's extended second-joint limit as in the paper's authors' planning
  model). Simple geometry: capsules for links (no contacts in simulation, kept for
  self-collision checks), one sphere per fingertip as the contact geometry, a box palm.

  Frame: the MJCF world frame is the hand frame. The palm is welded to it, facing up
  (+z, against gravity), the fingers pointing along -x, the thumb on +y... as in the authors'
  rotate-sphere setup (their world frame, hand root rotated by -90 deg about y).

  Joint order (the order of this file): index (ff) 0-3, middle (mf) 4-7, ring (rf) 8-11,
  thumb (th) 12-15. Include this file into a scene AFTER the object bodies so that the
  object's joints come first in qpos.
-->
<mujoco model="allegro_right">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="allegro">
      <joint type="hinge" axis="0 1 0" damping="0.01" armature="0.001"/>
      <position kp="4" kv="0.1" inheritrange="1"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.2 1"/>
      <default class="link">
        <geom type="capsule" size="0.0098"/>
      </default>
      <default class="fingertip">
        <geom type="sphere" size="0.012" contype="1" conaffinity="2" condim="3"
              friction="1 0.005 0.0001" rgba="0.9 0.9 0.9 1" group="0"/>
      </default>
      <default class="yaw">
        <joint axis="0 0 1" range="-0.47 0.47"/>
      </default>
      <default class="proximal">
        <joint range="-0.196 1.61"/>
      </default>
      <default class="medial">
        <joint range="-0.174 1.709"/>
      </default>
      <default class="distal">
        <joint range="-0.227 1.618"/>
      </default>
      <default class="thumb_base">
        <joint axis="-1 0 0" range="0.263 1.396"/>
      </default>
      <default class="thumb_proximal">
        <joint axis="0 0 1" range="-0.105 2.0"/>
      </default>
      <default class="thumb_medial">
        <joint range="-0.189 1.644"/>
      </default>
      <default class="thumb_distal">
        <joint range="-0.162 1.719"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" pos="-0.095 0 0" quat="0.70710678 0 -0.70710678 0" childclass="allegro">
      <inertial pos="-0.0093 0 -0.0475" mass="0.4154" diaginertia="4e-4 3.6e-4 1.3e-4"/>
      <geom name="palm" type="box" size="0.0204 0.0565 0.0475" pos="-0.0093 0 -0.0475"/>

      <!-- index -->
      <body name="ff_base" pos="0 0.0435 -0.001542" quat="0.999048 -0.0436194 0 0">
        <inertial pos="0 0 0.0082" mass="0.0119" diaginertia="1.95e-6 1.18e-6 1.5e-6"/>
        <joint name="ffj0" class="yaw"/>
        <geom name="ff_base" class="link" fromto="0 0 0 0 0 0.0164"/>
        <body name="ff_proximal" pos="0 0 0.0164">
          <inertial pos="0 0 0.027" mass="0.065" diaginertia="7.2e-5 7.4e-5 5.4e-6"/>
          <joint name="ffj1" class="proximal"/>
          <geom name="ff_proximal" class="link" fromto="0 0 0 0 0 0.054"/>
          <body name="ff_medial" pos="0 0 0.054">
            <inertial pos="0 0 0.0192" mass="0.0355" diaginertia="3.2e-5 3.1e-5 3.2e-6"/>
            <joint name="ffj2" class="medial"/>
            <geom name="ff_medial" class="link" fromto="0 0 0 0 0 0.0384"/>
            <body name="ff_distal" pos="0 0 0.0384">
              <inertial pos="0 0 0.0134" mass="0.0264" diaginertia="1.26e-5 1.18e-5 2.5e-6"/>
              <joint name="ffj3" class="distal"/>
              <geom name="ff_distal" class="link" fromto="0 0 0 0 0 0.0267"/>
              <geom name="ff_tip" class="fingertip" pos="0 0 0.0267"/>
            </body>
          </body>
        </body>
      </body>

      <!-- middle -->
      <body name="mf_base" pos="0 0 0.0007">
        <inertial pos="0 0 0.0082" mass="0.0119" diaginertia="1.95e-6 1.18e-6 1.5e-6"/>
        <joint name="mfj0" class="yaw"/>
        <geom name="mf_base" class="link" fromto="0 0 0 0 0 0.0164"/>
        <body name="mf_proximal" pos="0 0 0.0164">
          <inertial pos="0 0 0.027" mass="0.065" diaginertia="7.2e-5 7.4e-5 5.4e-6"/>
          <joint name="mfj1" class="proximal"/>
          <geom name="mf_proximal" class="link" fromto="0 0 0 0 0 0.054"/>
          <body name="mf_medial" pos="0 0 0.054">
            <inertial pos="0 0 0.0192" mass="0.0355" diaginertia="3.2e-5 3.1e-5 3.2e-6"/>
            <joint name="mfj2" class="medial"/>
            <geom name="mf_medial" class="link" fromto="0 0 0 0 0 0.0384"/>
            <body name="mf_distal" pos="0 0 0.0384">
              <inertial pos="0 0 0.0134" mass="0.0264" diaginertia="1.26e-5 1.18e-5 2.5e-6"/>
              <joint name="mfj3" class="distal"/>
              <geom name="mf_distal" class="link" fromto="0 0 0 0 0 0.0267"/>
              <geom name="mf_tip" class="fingertip" pos="0 0 0.0267"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ring -->
      <body name="rf_base" pos="0 -0.0435 -0.001542" quat="0.999048 0.0436194 0 0">
        <inertial pos="0 0 0.0082" mass="0.0119" diaginertia="1.95e-6 1.18e-6 1.5e-6"/>
        <joint name="rfj0" class="yaw"/>
        <geom name="rf_base" class="link" fromto="0 0 0 0 0 0.0164"/>
        <body name="rf_proximal" pos="0 0 0.0164">
          <inertial pos="0 0 0.027" mass="0.065" diaginertia="7.2e-5 7.4e-5 5.4e-6"/>
          <joint name="rfj1" class="proximal"/>
          <geom name="rf_proximal" class="link" fromto="0 0 0 0 0 0.054"/>
          <body name="rf_medial" pos="0 0 0.054">
            <inertial pos="0 0 0.0192" mass="0.0355" diaginertia="3.2e-5 3.1e-5 3.2e-6"/>
            <joint name="rfj2" class="medial"/>
            <geom name="rf_medial" class="link" fromto="0 0 0 0 0 0.0384"/>
            <body name="rf_distal" pos="0 0 0.0384">
              <inertial pos="0 0 0.0134" mass="0.0264" diaginertia="1.26e-5 1.18e-5 2.5e-6"/>
              <joint name="rfj3" class="distal"/>
              <geom name="rf_distal" class="link" fromto="0 0 0 0 0 0.0267"/>
              <geom name="rf_tip" class="fingertip" pos="0 0 0.0267"/>
            </body>
          </body>
        </body>
      </body>

      <!-- thumb -->
      <body name="th_base" pos="-0.0182 0.019333 -0.045987"
            quat="0.477714 -0.521334 -0.521334 -0.477714">
        <inertial pos="-0.0179 0.009 0.0145" mass="0.0176" diaginertia="1.3e-5 1.0e-5 8.1e-6"/>
        <joint name="thj0" class="thumb_base"/>
        <geom name="th_base" class="link" fromto="0 0 0 -0.027 0.005 0.0399"/>
        <body name="th_proximal" pos="-0.027 0.005 0.0399">
          <inertial pos="0 0 0.0089" mass="0.0119" diaginertia="1.93e-6 1.15e-6 1.5e-6"/>
          <joint name="thj1" class="thumb_proximal"/>
          <geom name="th_proximal" class="link" fromto="0 0 0 0 0 0.0177"/>
          <body name="th_medial" pos="0 0 0.0177">
            <inertial pos="0 0 0.0257" mass="0.038" diaginertia="3.7e-5 3.5e-5 3.6e-6"/>
            <joint name="thj2" class="thumb_medial"/>
            <geom name="th_medial" class="link" fromto="0 0 0 0 0 0.0514"/>
            <body name="th_distal" pos="0 0 0.0514">
              <inertial pos="0 0 0.0128" mass="0.0556" diaginertia="7.1e-5 6.6e-5 2.0e-5"/>
              <joint name="thj3" class="thumb_distal"/>
              <geom name="th_distal" class="link" fromto="0 0 0 0 0 0.042"/>
              <geom name="th_tip" class="fingertip" pos="0 0 0.042"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="ffa0" joint="ffj0" class="allegro"/>
    <position name="ffa1" joint="ffj1" class="allegro"/>
    <position name="ffa2" joint="ffj2" class="allegro"/>
    <position name="ffa3" joint="ffj3" class="allegro"/>
    <position name="mfa0" joint="mfj0" class="allegro"/>
    <position name="mfa1" joint="mfj1" class="allegro"/>
    <position name="mfa2" joint="mfj2" class="allegro"/>
    <position name="mfa3" joint="mfj3" class="allegro"/>
    <position name="rfa0" joint="rfj0" class="allegro"/>
    <position name="rfa1" joint="rfj1" class="allegro"/>
    <position name="rfa2" joint="rfj2" class="allegro"/>
    <position name="rfa3" joint="rfj3" class="allegro"/>
    <position name="tha0" joint="thj0" class="allegro"/>
    <position name="tha1" joint="thj1" class="allegro"/>
    <position name="tha2" joint="thj2" class="allegro"/>
    <position name="tha3" joint="thj3" class="allegro"/>
  </actuator>
</mujoco>
