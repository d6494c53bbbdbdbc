<!-- Cassie as the 12-DoF open chain used by legged_gym / VIP-Loco, written for viploco from
     the fact sheet (section A2, model VcasU). Primitive collision only; see README.md. -->
<mujoco model="cassie">
  <compiler angle="radian" autolimits="true" fusestatic="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="cassie">
      <joint type="hinge" armature="0.01" damping="0" frictionloss="0"/>
      <geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
      <site group="4" rgba="1 0 0 1"/>
      <position forcelimited="true"/>
      <!-- Kp / Kd / effort per joint kind [Vcas = LGcas, VcasU] -->
      <default class="abduction">
        <position kp="100" kv="3" forcerange="-112 112"/>
      </default>
      <default class="rotation">
        <position kp="100" kv="3" forcerange="-112 112"/>
      </default>
      <default class="flexion">
        <position kp="200" kv="6" forcerange="-195 195"/>
      </default>
      <default class="knee">
        <position kp="200" kv="6" forcerange="-195 195"/>
      </default>
      <default class="ankle">
        <position kp="200" kv="6" forcerange="-195 195"/>
      </default>
      <default class="toe">
        <position kp="40" kv="1" forcerange="-45 45"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.3 0.3 0.35 1"/>
      </default>
      <!-- collision masks: feet 1, penalty bodies 2, termination bodies 4 (floor contype 7) -->
      <default class="foot">
        <geom type="capsule" size="0.02" contype="0" conaffinity="1" group="3" rgba="0.8 0.3 0.3 1"/>
      </default>
      <default class="penalty">
        <geom type="capsule" contype="0" conaffinity="2" group="3" rgba="0.3 0.8 0.3 0.5"/>
      </default>
      <default class="termination">
        <geom contype="0" conaffinity="4" group="3" rgba="0.3 0.3 0.8 0.5"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="pelvis" pos="0 0 1.0" childclass="cassie">
      <freejoint name="root"/>
      <inertial pos="0.0507 0 0.0284" mass="10.33" fullinertia="0.0942 0.084 0.113 0 0.015 0"/>
      <geom name="pelvis_col" class="termination" type="sphere" size="0.15"/>
      <geom class="visual" type="sphere" size="0.12"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="depth_camera" pos="0.20 0 0.03" euler="0 0.5235988 0" size="0.01"/>
      <!-- URDF "base" link (0.1 kg, fixed to the pelvis), fused into the pelvis by fusestatic -->
      <body name="pelvis_base" pos="0.03155 0 -0.07996">
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-5 1e-5 1e-5"/>
      </body>
    <!-- left leg -->
      <body name="left_pelvis_abduction" pos="0.021 0.135 0" euler="0 1.5707963 0">
        <body name="left_pelvis_rotation" pos="0 0 -0.07" euler="0 -1.5707963 0">
          <inertial pos="0.0257 0.0001 0.0179" mass="1.82" diaginertia="0.00272 0.00559 0.00464"/>
          <joint name="hip_abduction_left" axis="1 0 0" range="-0.2618 0.3927" class="abduction"/>
          <geom class="visual" type="cylinder" size="0.06 0.04" pos="0 0 -0.05"/>
          <body name="left_hip" pos="0 0 -0.09" xyaxes="0 0 -1 1 0 0">
            <inertial pos="-0.0557 0 0" mass="1.17" diaginertia="0.000842 0.00608 0.00644"/>
            <joint name="hip_rotation_left" axis="-1 0 0" range="-0.3927 0.3927" class="rotation"/>
            <geom class="visual" type="cylinder" size="0.06 0.05"/>
            <body name="left_thigh">
              <inertial pos="0.0598 0.0001 -0.0358" mass="5.52" fullinertia="0.018 0.0563 0.0498 0 -0.0117 0"/>
              <joint name="hip_flexion_left" axis="0 0 1" range="-0.8727 1.3963" class="flexion"/>
              <geom class="visual" type="capsule" size="0.06" fromto="0 0 0 0.12 0 0.0045"/>
              <body name="left_shin" pos="0.12 0 0.0045">
                <inertial pos="0.1834 0.0012 0.0002" mass="0.577" diaginertia="0.00036 0.0341 0.0341"/>
                <joint name="thigh_joint_left" axis="0 0 1" range="-2.8623 -0.6458" class="knee"/>
                <geom class="visual" type="capsule" size="0.03" fromto="0 0 0 0.4348 0.02 0"/>
                <geom name="left_shin_col" class="penalty" size="0.03" fromto="0.03 0.0014 0 0.40 0.0184 0"/>
                <body name="left_tarsus" pos="0.4348 0.02 0">
                  <inertial pos="0.1105 -0.0306 -0.0013" mass="0.782" fullinertia="0.00113 0.0231 0.0239 -0.00288 0 0"/>
                  <joint name="ankle_joint_left" axis="0 0 1" range="0.6458 2.8623" class="ankle"/>
                  <geom class="visual" type="capsule" size="0.025" fromto="0 0 0 0.408 -0.04 0"/>
                  <geom name="left_tarsus_col" class="penalty" size="0.03" fromto="0.03 -0.0029 0 0.33 -0.0324 0"/>
                  <body name="left_toe" pos="0.408 -0.04 0">
                    <inertial pos="0.0047 0.0275 -0.0001" mass="0.15" diaginertia="0.000287 0.000171 0.000457"/>
                    <joint name="toe_joint_left" axis="0 0 1" range="-2.4435 -0.5236" class="toe"/>
                    <geom name="left_toe" class="foot" fromto="-0.016955 0.071249 0.000000 0.076955 -0.011249 0.000000"/>
                    <site name="left_toe_site" pos="0.03 0.03 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    <!-- right leg -->
      <body name="right_pelvis_abduction" pos="0.021 -0.135 0" euler="0 1.5707963 0">
        <body name="right_pelvis_rotation" pos="0 0 -0.07" euler="0 -1.5707963 0">
          <inertial pos="0.0257 -0.0001 0.0179" mass="1.82" diaginertia="0.00272 0.00559 0.00464"/>
          <joint name="hip_abduction_right" axis="1 0 0" range="-0.3927 0.2618" class="abduction"/>
          <geom class="visual" type="cylinder" size="0.06 0.04" pos="0 0 -0.05"/>
          <body name="right_hip" pos="0 0 -0.09" xyaxes="0 0 -1 1 0 0">
            <inertial pos="-0.0557 0 0" mass="1.17" diaginertia="0.000842 0.00608 0.00644"/>
            <joint name="hip_rotation_right" axis="-1 0 0" range="-0.3927 0.3927" class="rotation"/>
            <geom class="visual" type="cylinder" size="0.06 0.05"/>
            <body name="right_thigh">
              <inertial pos="0.0598 0.0001 0.0358" mass="5.52" fullinertia="0.018 0.0563 0.0498 0 0.0117 0"/>
              <joint name="hip_flexion_right" axis="0 0 1" range="-0.8727 1.3963" class="flexion"/>
              <geom class="visual" type="capsule" size="0.06" fromto="0 0 0 0.12 0 -0.0045"/>
              <body name="right_shin" pos="0.12 0 -0.0045">
                <inertial pos="0.1834 0.0012 -0.0002" mass="0.577" diaginertia="0.00036 0.0341 0.0341"/>
                <joint name="thigh_joint_right" axis="0 0 1" range="-2.8623 -0.6458" class="knee"/>
                <geom class="visual" type="capsule" size="0.03" fromto="0 0 0 0.4348 0.02 0"/>
                <geom name="right_shin_col" class="penalty" size="0.03" fromto="0.03 0.0014 0 0.40 0.0184 0"/>
                <body name="right_tarsus" pos="0.4348 0.02 0">
                  <inertial pos="0.1105 -0.0306 0.0013" mass="0.782" fullinertia="0.00113 0.0231 0.0239 -0.00288 0 0"/>
                  <joint name="ankle_joint_right" axis="0 0 1" range="0.6458 2.8623" class="ankle"/>
                  <geom class="visual" type="capsule" size="0.025" fromto="0 0 0 0.408 -0.04 0"/>
                  <geom name="right_tarsus_col" class="penalty" size="0.03" fromto="0.03 -0.0029 0 0.33 -0.0324 0"/>
                  <body name="right_toe" pos="0.408 -0.04 0">
                    <inertial pos="0.0047 0.0275 0.0001" mass="0.15" diaginertia="0.000287 0.000171 0.000457"/>
                    <joint name="toe_joint_right" axis="0 0 1" range="-2.4435 -0.5236" class="toe"/>
                    <geom name="right_toe" class="foot" fromto="-0.016955 0.071249 0.000000 0.076955 -0.011249 0.000000"/>
                    <site name="right_toe_site" pos="0.03 0.03 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="hip_abduction_left" joint="hip_abduction_left" class="abduction"/>
    <position name="hip_rotation_left" joint="hip_rotation_left" class="rotation"/>
    <position name="hip_flexion_left" joint="hip_flexion_left" class="flexion"/>
    <position name="thigh_joint_left" joint="thigh_joint_left" class="knee"/>
    <position name="ankle_joint_left" joint="ankle_joint_left" class="ankle"/>
    <position name="toe_joint_left" joint="toe_joint_left" class="toe"/>
    <position name="hip_abduction_right" joint="hip_abduction_right" class="abduction"/>
    <position name="hip_rotation_right" joint="hip_rotation_right" class="rotation"/>
    <position name="hip_flexion_right" joint="hip_flexion_right" class="flexion"/>
    <position name="thigh_joint_right" joint="thigh_joint_right" class="knee"/>
    <position name="ankle_joint_right" joint="ankle_joint_right" class="ankle"/>
    <position name="toe_joint_right" joint="toe_joint_right" class="toe"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.8547 1 0 0 0 0.1 0 1.0 -1.8 1.57 -1.57 -0.1 0 1.0 -1.8 1.57 -1.57" ctrl="0.1 0 1.0 -1.8 1.57 -1.57 -0.1 0 1.0 -1.8 1.57 -1.57"/>
  </keyframe>
</mujoco>
