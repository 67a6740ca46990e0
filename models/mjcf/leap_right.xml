<!--
  LEAP Hand (CMU), right hand, 16 DoF. Written for inhand from public numbers (joint origins,
  axes and limits of the LEAP_Hand_Sim URDF / LEAP_Hand_API, as also used by mujoco_menagerie
  `leap_hand`). Simple geometry: capsules for links (no contacts in simulation, kept for
  self-collision checks), one sphere per fingertip as the contact geometry, a box palm.

  Frame: the MJCF world frame is the hand frame; the palm is welded to it at the origin
  (palm_lower frame of the URDF).

  Kinematic (= file = qpos) order per finger: MCP flexion ("forward", motor 1/5/9), MCP side
  (motor 0/4/8), PIP, DIP; thumb: motors 12, 13, 14, 15. In the real hand the side joint
  sits AFTER the flexion joint in the chain, so no tree can list motor IDs in order 0..15;
  the scene file gives `motor_ids` (motor ID of each model joint) for the hardware driver.
  Include this file into a scene AFTER the object bodies so the object's joints come first.
-->
<mujoco model="leap_right">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="leap">
      <joint type="hinge" axis="0 0 -1" damping="0.01" armature="0.001"/>
      <position kp="4" kv="0.1" inheritrange="1"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.2 1"/>
      <default class="link">
        <geom type="capsule" size="0.009"/>
      </default>
      <default class="fingertip">
        <geom type="sphere" size="0.012" contype="1" conaffinity="2" condim="3"
              friction="1 0.005 0.0001" rgba="0.9 0.9 0.9 1" group="0"/>
      </default>
      <default class="flex">
        <joint range="-0.314 2.23"/>
      </default>
      <default class="side">
        <joint range="-1.047 1.047"/>
      </default>
      <default class="pip">
        <joint range="-0.506 1.885"/>
      </default>
      <default class="dip">
        <joint range="-0.366 2.042"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" childclass="leap">
      <inertial pos="-0.05 -0.04 -0.01" mass="0.237" diaginertia="3.5e-4 2.6e-4 5.3e-4"/>
      <geom name="palm" type="box" size="0.045 0.06 0.013" pos="-0.045 -0.035 -0.012"/>

      <!-- index -->
      <body name="if_bs" pos="-0.00709 0.02306 -0.01872" quat="0.500003 0.5 0.5 -0.499997">
        <inertial pos="-0.0225 0.0339 0.0164" mass="0.044" diaginertia="1.5e-5 1.2e-5 7.8e-6"/>
        <joint name="if_flex" class="flex"/>
        <geom name="if_bs" class="link" fromto="0 0 0.0145 -0.0122 0.0381 0.0145"/>
        <body name="if_px" pos="-0.0122 0.0381 0.0145" quat="0.500003 -0.5 -0.499997 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" mass="0.032" diaginertia="4.8e-6 4.2e-6 2.9e-6"/>
          <joint name="if_side" class="side"/>
          <geom name="if_px" class="link" fromto="0 0 0 0.015 0.0143 -0.013"/>
          <body name="if_md" pos="0.015 0.0143 -0.013" quat="0.500003 0.5 -0.5 0.499997">
            <inertial pos="0.0054 -0.0291 0.015" mass="0.037" diaginertia="8.3e-6 8.2e-6 5.4e-6"/>
            <joint name="if_pip" class="pip"/>
            <geom name="if_md" class="link" fromto="0 0 0.0145 0 -0.0361 0.0145"/>
            <body name="if_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" mass="0.016" diaginertia="3.7e-6 3.0e-6 1.7e-6"/>
              <joint name="if_dip" class="dip"/>
              <geom name="if_ds" class="link" fromto="0 0 0.0145 0 -0.042 0.0145"/>
              <geom name="if_tip" class="fingertip" pos="0 -0.042 0.0145"/>
            </body>
          </body>
        </body>
      </body>

      <!-- middle -->
      <body name="mf_bs" pos="-0.00709 -0.02239 -0.01872" quat="0.500003 0.5 0.5 -0.499997">
        <inertial pos="-0.0225 0.0339 0.0164" mass="0.044" diaginertia="1.5e-5 1.2e-5 7.8e-6"/>
        <joint name="mf_flex" class="flex"/>
        <geom name="mf_bs" class="link" fromto="0 0 0.0145 -0.0122 0.0381 0.0145"/>
        <body name="mf_px" pos="-0.0122 0.0381 0.0145" quat="0.500003 -0.5 -0.499997 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" mass="0.032" diaginertia="4.8e-6 4.2e-6 2.9e-6"/>
          <joint name="mf_side" class="side"/>
          <geom name="mf_px" class="link" fromto="0 0 0 0.015 0.0143 -0.013"/>
          <body name="mf_md" pos="0.015 0.0143 -0.013" quat="0.500003 0.5 -0.5 0.499997">
            <inertial pos="0.0054 -0.0291 0.015" mass="0.037" diaginertia="8.3e-6 8.2e-6 5.4e-6"/>
            <joint name="mf_pip" class="pip"/>
            <geom name="mf_md" class="link" fromto="0 0 0.0145 0 -0.0361 0.0145"/>
            <body name="mf_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" mass="0.016" diaginertia="3.7e-6 3.0e-6 1.7e-6"/>
              <joint name="mf_dip" class="dip"/>
              <geom name="mf_ds" class="link" fromto="0 0 0.0145 0 -0.042 0.0145"/>
              <geom name="mf_tip" class="fingertip" pos="0 -0.042 0.0145"/>
            </body>
          </body>
        </body>
      </body>

      <!-- ring -->
      <body name="rf_bs" pos="-0.00710 -0.06784 -0.01872" quat="0.500003 0.5 0.5 -0.499997">
        <inertial pos="-0.0225 0.0339 0.0164" mass="0.044" diaginertia="1.5e-5 1.2e-5 7.8e-6"/>
        <joint name="rf_flex" class="flex"/>
        <geom name="rf_bs" class="link" fromto="0 0 0.0145 -0.0122 0.0381 0.0145"/>
        <body name="rf_px" pos="-0.0122 0.0381 0.0145" quat="0.500003 -0.5 -0.499997 0.5">
          <inertial pos="0.0075 -0.0002 -0.011" mass="0.032" diaginertia="4.8e-6 4.2e-6 2.9e-6"/>
          <joint name="rf_side" class="side"/>
          <geom name="rf_px" class="link" fromto="0 0 0 0.015 0.0143 -0.013"/>
          <body name="rf_md" pos="0.015 0.0143 -0.013" quat="0.500003 0.5 -0.5 0.499997">
            <inertial pos="0.0054 -0.0291 0.015" mass="0.037" diaginertia="8.3e-6 8.2e-6 5.4e-6"/>
            <joint name="rf_pip" class="pip"/>
            <geom name="rf_md" class="link" fromto="0 0 0.0145 0 -0.0361 0.0145"/>
            <body name="rf_ds" pos="0 -0.0361 0.0002">
              <inertial pos="-0.0009 -0.027 0.0146" mass="0.016" diaginertia="3.7e-6 3.0e-6 1.7e-6"/>
              <joint name="rf_dip" class="dip"/>
              <geom name="rf_ds" class="link" fromto="0 0 0.0145 0 -0.042 0.0145"/>
              <geom name="rf_tip" class="fingertip" pos="0 -0.042 0.0145"/>
            </body>
          </body>
        </body>
      </body>

      <!-- thumb -->
      <body name="th_mp" pos="-0.0694 -0.00124 -0.02162" quat="0.707109 0 0.707105 0">
        <inertial pos="-0.0075 -0.0002 -0.011" mass="0.032" diaginertia="4.8e-6 4.2e-6 2.9e-6"/>
        <joint name="th_cmc" range="-0.349 2.094"/>
        <geom name="th_mp" class="link" fromto="0 0 0 0 0.0143 -0.013"/>
        <body name="th_bs" pos="0 0.0143 -0.013" quat="0.500003 0.5 -0.5 0.499997">
          <inertial pos="0 0 -0.0071" mass="0.003" diaginertia="6e-7 5.5e-7 2.2e-7"/>
          <joint name="th_axl" range="-0.47 2.443"/>
          <geom name="th_bs" class="link" fromto="0 0 0 0 0.0145 -0.017"/>
          <body name="th_px" pos="0 0.0145 -0.017" quat="0.707109 -0.707105 0 0">
            <inertial pos="-0.0021 0.0159 -0.0137" mass="0.038" diaginertia="8.5e-6 7.7e-6 3.8e-6"/>
            <joint name="th_mcp" range="-1.2 1.9"/>
            <geom name="th_px" class="link" fromto="0 0 -0.0145 0 0.0466 -0.0145"/>
            <body name="th_ds" pos="0 0.0466 0.0002" quat="0 0 0 1">
              <inertial pos="0.001 -0.0242 -0.0144" mass="0.049" diaginertia="2.0e-5 2.0e-5 4.3e-6"/>
              <joint name="th_ipl" range="-1.34 1.88"/>
              <geom name="th_ds" class="link" fromto="0 0 -0.0145 0 -0.05 -0.0145"/>
              <geom name="th_tip" class="fingertip" pos="0 -0.05 -0.0145"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="if_flex" joint="if_flex" class="leap"/>
    <position name="if_side" joint="if_side" class="leap"/>
    <position name="if_pip" joint="if_pip" class="leap"/>
    <position name="if_dip" joint="if_dip" class="leap"/>
    <position name="mf_flex" joint="mf_flex" class="leap"/>
    <position name="mf_side" joint="mf_side" class="leap"/>
    <position name="mf_pip" joint="mf_pip" class="leap"/>
    <position name="mf_dip" joint="mf_dip" class="leap"/>
    <position name="rf_flex" joint="rf_flex" class="leap"/>
    <position name="rf_side" joint="rf_side" class="leap"/>
    <position name="rf_pip" joint="rf_pip" class="leap"/>
    <position name="rf_dip" joint="rf_dip" class="leap"/>
    <position name="th_cmc" joint="th_cmc" class="leap"/>
    <position name="th_axl" joint="th_axl" class="leap"/>
    <position name="th_mcp" joint="th_mcp" class="leap"/>
    <position name="th_ipl" joint="th_ipl" class="leap"/>
  </actuator>
</mujoco>
