<!-- LimX TRON1 wheel-foot (TronA1-W), written for viploco from the fact sheet (section A3,
     model VtrU). Primitive collision only (wheels are spheres, see README.md). -->
<mujoco model="trona1w">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="trona1w">
      <joint type="hinge" armature="0.01" damping="0" frictionloss="0"/>
      <geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
      <site group="4" rgba="1 0 0 1"/>
      <!-- legs: Kp 42, Kd 2.5, effort 80; wheels: Kd 0.8, effort 40 [Vtr, VtrE, VtrU] -->
      <default class="leg">
        <position kp="42" kv="2.5" forcelimited="true" forcerange="-80 80"/>
      </default>
      <default class="wheel">
        <joint limited="false"/>
        <velocity kv="0.8" forcelimited="true" forcerange="-40 40"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.3 0.3 0.35 1"/>
      </default>
      <!-- collision masks: feet 1, penalty bodies 2, termination bodies 4 (floor contype 7) -->
      <default class="foot">
        <geom type="sphere" size="0.127" contype="0" conaffinity="1" group="3" rgba="0.8 0.3 0.3 0.5"/>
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
    <body name="base_Link" pos="0 0 0.9664" childclass="trona1w">
      <freejoint name="root"/>
      <inertial pos="0.04576 0.00014 -0.16398" mass="9.585" fullinertia="0.14011 0.110641 0.098945 0 0.028184 0"/>
      <geom name="base_col" class="termination" type="box" size="0.135 0.13 0.095" pos="0.03 0 -0.072"/>
      <geom class="visual" type="box" size="0.135 0.13 0.095" pos="0.03 0 -0.072"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="depth_camera" pos="0.14 0 0.03" euler="0 0.5235988 0" size="0.01"/>
      <body name="abad_L" pos="0.05556 0.105 -0.2602">
        <inertial pos="-0.06977 0.04479 0.00057" mass="1.469" diaginertia="0.001555 0.002359 0.002081"/>
        <joint name="abad_L" axis="1 0 0" range="-0.38397 1.39626" class="leg"/>
        <geom name="abad_L_col" class="termination" type="sphere" size="0.05"/>
        <geom class="visual" type="cylinder" size="0.05 0.025" quat="0.707107 0 0.707107 0"/>
        <body name="hip_L" pos="-0.077 0.0205 0">
          <inertial pos="-0.02869 -0.0477 -0.03992" mass="2.3" fullinertia="0.016937 0.022853 0.009334 0 -0.009233 0"/>
          <joint name="hip_L" axis="0 1 0" range="-1.012291 1.396263" class="leg"/>
          <geom class="visual" type="capsule" size="0.035" fromto="-0.13792 -0.03000 -0.20471 -0.06208 -0.03000 -0.07529"/>
          <geom name="hip_L_col" class="penalty" size="0.035" fromto="-0.13792 -0.03000 -0.20471 -0.06208 -0.03000 -0.07529"/>
          <body name="knee_L" pos="-0.15 -0.0205 -0.25981">
            <inertial pos="0.11913 0.01106 -0.20363" mass="1.49" fullinertia="0.013233 0.017661 0.005017 0 0.006936 0"/>
            <joint name="knee_L" axis="0 -1 0" range="-0.872665 1.361357" class="leg"/>
            <geom class="visual" type="capsule" size="0.015" fromto="0.14595 0.00000 -0.23083 0.01005 0.00000 -0.00917"/>
            <geom name="knee_L_col" class="penalty" size="0.015" fromto="0.14595 0.00000 -0.23083 0.01005 0.00000 -0.00917"/>
            <site name="wheel_L_site" pos="0.15 0.0435 -0.25981" size="0.01"/>
            <body name="wheel_L" pos="0.15 0.0435 -0.25981">
              <inertial pos="0 0.00807 0" mass="1.08" diaginertia="0.005155 0.009743 0.005154"/>
              <joint name="wheel_L" axis="0 1 0" class="wheel"/>
              <geom name="wheel_L" class="foot"/>
              <geom class="visual" type="cylinder" size="0.127 0.025" quat="0.707107 0.707107 0 0"/>
            </body>
          </body>
        </body>
      </body>
      <body name="abad_R" pos="0.05556 -0.105 -0.2602">
        <inertial pos="-0.06977 -0.04479 0.00057" mass="1.469" diaginertia="0.001555 0.002359 0.002081"/>
        <joint name="abad_R" axis="1 0 0" range="-1.39626 0.38397" class="leg"/>
        <geom name="abad_R_col" class="termination" type="sphere" size="0.05"/>
        <geom class="visual" type="cylinder" size="0.05 0.025" quat="0.707107 0 0.707107 0"/>
        <body name="hip_R" pos="-0.077 -0.0205 0">
          <inertial pos="-0.02869 0.0477 -0.03992" mass="2.3" fullinertia="0.016937 0.022853 0.009334 0 -0.009233 0"/>
          <joint name="hip_R" axis="0 -1 0" range="-1.396263 1.012291" class="leg"/>
          <geom class="visual" type="capsule" size="0.035" fromto="-0.13792 0.03000 -0.20471 -0.06208 0.03000 -0.07529"/>
          <geom name="hip_R_col" class="penalty" size="0.035" fromto="-0.13792 0.03000 -0.20471 -0.06208 0.03000 -0.07529"/>
          <body name="knee_R" pos="-0.15 0.0205 -0.25981">
            <inertial pos="0.11913 -0.01106 -0.20363" mass="1.49" fullinertia="0.013233 0.017661 0.005017 0 0.006936 0"/>
            <joint name="knee_R" axis="0 1 0" range="-1.361357 0.872665" class="leg"/>
            <geom class="visual" type="capsule" size="0.015" fromto="0.14595 0.00000 -0.23083 0.01005 0.00000 -0.00917"/>
            <geom name="knee_R_col" class="penalty" size="0.015" fromto="0.14595 0.00000 -0.23083 0.01005 0.00000 -0.00917"/>
            <site name="wheel_R_site" pos="0.15 -0.0435 -0.25981" size="0.01"/>
            <body name="wheel_R" pos="0.15 -0.0435 -0.25981">
              <inertial pos="0 -0.00807 0" mass="1.08" diaginertia="0.005155 0.009743 0.005154"/>
              <joint name="wheel_R" axis="0 1 0" class="wheel"/>
              <geom name="wheel_R" class="foot"/>
              <geom class="visual" type="cylinder" size="0.127 0.025" quat="0.707107 0.707107 0 0"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="abad_L" joint="abad_L" class="leg"/>
    <position name="hip_L" joint="hip_L" class="leg"/>
    <position name="knee_L" joint="knee_L" class="leg"/>
    <velocity name="wheel_L" joint="wheel_L" class="wheel"/>
    <position name="abad_R" joint="abad_R" class="leg"/>
    <position name="hip_R" joint="hip_R" class="leg"/>
    <position name="knee_R" joint="knee_R" class="leg"/>
    <velocity name="wheel_R" joint="wheel_R" class="wheel"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.9068 1 0 0 0 0 0 0 0 0 0 0 0" ctrl="0 0 0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
