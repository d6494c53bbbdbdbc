<!-- Unitree Go1, written for viploco from the fact sheet (section A1, model Vg1U).
     Primitive collision only; see README.md for the provenance of every number. -->
<mujoco model="go1">
  <compiler angle="radian" autolimits="true" fusestatic="true"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="go1">
      <joint type="hinge" armature="0.01" damping="0" frictionloss="0"/>
      <geom contype="0" conaffinity="0" condim="3" friction="1 0.005 0.0001"/>
      <site group="4" rgba="1 0 0 1"/>
      <position forcelimited="true" forcerange="-33.5 33.5" kp="40" kv="1"/>
      <default class="hip">
        <joint axis="1 0 0" range="-0.802851 0.802851"/>
      </default>
      <default class="thigh">
        <joint axis="0 1 0" range="-1.047198 4.188790"/>
      </default>
      <default class="calf">
        <joint axis="0 1 0" range="-2.696534 -0.916298"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.2 0.2 0.2 1"/>
      </default>
      <!-- collision masks: feet 1, penalty bodies 2, termination bodies 4 (floor contype 7) -->
      <default class="foot">
        <geom type="sphere" size="0.02" contype="0" conaffinity="1" group="3" rgba="0.8 0.3 0.3 1"/>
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
    <body name="trunk" pos="0 0 0.32" childclass="go1">
      <freejoint name="root"/>
      <!-- 4.8 kg trunk + 0.001 kg imu merged (collapse_fixed_joints) -->
      <inertial pos="0.011611 0.004437 0.000108" mass="4.801" fullinertia="0.016131 0.036508 0.044694 0.00059 0 0"/>
      <geom name="trunk_col" class="termination" type="box" size="0.1881 0.04675 0.057"/>
      <geom class="visual" type="box" size="0.1881 0.04675 0.057"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="depth_camera" pos="0.27 0 0.03" euler="0 0 0" size="0.01"/>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.00541 0.00074 0" mass="0.510299" diaginertia="0.000305 0.000591 0.000397"/>
        <joint name="FR_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003468 0.018947 -0.032736" mass="0.898919" fullinertia="0.0054 0.00514 0.00102 0 0.00034 0"/>
          <joint name="FR_thigh" class="thigh"/>
          <geom class="visual" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.213"/>
          <geom name="FR_thigh_col" class="penalty" size="0.015" fromto="0 0 -0.02 0 0 -0.19"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.006286 0.001307 -0.122269" mass="0.158015" fullinertia="0.00361 0.00363 0.000035 0 -0.00013 0"/>
            <joint name="FR_calf" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.213"/>
            <geom name="FR_calf_col" class="penalty" size="0.01" fromto="0 0 -0.02 0 0 -0.18"/>
            <body name="FR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="FR_foot" class="foot"/>
              <site name="FR_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.00541 -0.00074 0" mass="0.510299" diaginertia="0.000305 0.000591 0.000397"/>
        <joint name="FL_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003468 -0.018947 -0.032736" mass="0.898919" fullinertia="0.0054 0.00514 0.00102 0 0.00034 0"/>
          <joint name="FL_thigh" class="thigh"/>
          <geom class="visual" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.213"/>
          <geom name="FL_thigh_col" class="penalty" size="0.015" fromto="0 0 -0.02 0 0 -0.19"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.006286 0.001307 -0.122269" mass="0.158015" fullinertia="0.00361 0.00363 0.000035 0 -0.00013 0"/>
            <joint name="FL_calf" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.213"/>
            <geom name="FL_calf_col" class="penalty" size="0.01" fromto="0 0 -0.02 0 0 -0.18"/>
            <body name="FL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="FL_foot" class="foot"/>
              <site name="FL_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.00541 0.00074 0" mass="0.510299" diaginertia="0.000305 0.000591 0.000397"/>
        <joint name="RR_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.003468 0.018947 -0.032736" mass="0.898919" fullinertia="0.0054 0.00514 0.00102 0 0.00034 0"/>
          <joint name="RR_thigh" class="thigh"/>
          <geom class="visual" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.213"/>
          <geom name="RR_thigh_col" class="penalty" size="0.015" fromto="0 0 -0.02 0 0 -0.19"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.006286 0.001307 -0.122269" mass="0.158015" fullinertia="0.00361 0.00363 0.000035 0 -0.00013 0"/>
            <joint name="RR_calf" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.213"/>
            <geom name="RR_calf_col" class="penalty" size="0.01" fromto="0 0 -0.02 0 0 -0.18"/>
            <body name="RR_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="RR_foot" class="foot"/>
              <site name="RR_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.00541 -0.00074 0" mass="0.510299" diaginertia="0.000305 0.000591 0.000397"/>
        <joint name="RL_hip" class="hip"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" quat="0.707107 0.707107 0 0"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.003468 -0.018947 -0.032736" mass="0.898919" fullinertia="0.0054 0.00514 0.00102 0 0.00034 0"/>
          <joint name="RL_thigh" class="thigh"/>
          <geom class="visual" type="capsule" size="0.02" fromto="0 0 0 0 0 -0.213"/>
          <geom name="RL_thigh_col" class="penalty" size="0.015" fromto="0 0 -0.02 0 0 -0.19"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.006286 0.001307 -0.122269" mass="0.158015" fullinertia="0.00361 0.00363 0.000035 0 -0.00013 0"/>
            <joint name="RL_calf" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.213"/>
            <geom name="RL_calf_col" class="penalty" size="0.01" fromto="0 0 -0.02 0 0 -0.18"/>
            <body name="RL_foot" pos="0 0 -0.213">
              <inertial pos="0 0 0" mass="0.06" diaginertia="9.6e-06 9.6e-06 9.6e-06"/>
              <geom name="RL_foot" class="foot"/>
              <site name="RL_foot_site" size="0.01"/>
            </body>
          </body>
        </body>
      </body>

    </body>
  </worldbody>

  <actuator>
    <position name="FR_hip" joint="FR_hip" class="go1"/>
    <position name="FR_thigh" joint="FR_thigh" class="go1"/>
    <position name="FR_calf" joint="FR_calf" class="go1"/>
    <position name="FL_hip" joint="FL_hip" class="go1"/>
    <position name="FL_thigh" joint="FL_thigh" class="go1"/>
    <position name="FL_calf" joint="FL_calf" class="go1"/>
    <position name="RR_hip" joint="RR_hip" class="go1"/>
    <position name="RR_thigh" joint="RR_thigh" class="go1"/>
    <position name="RR_calf" joint="RR_calf" class="go1"/>
    <position name="RL_hip" joint="RL_hip" class="go1"/>
    <position name="RL_thigh" joint="RL_thigh" class="go1"/>
    <position name="RL_calf" joint="RL_calf" class="go1"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0.318 0.999944 0 -0.0105685 0 -0.1 0.8 -1.5 0.1 0.8 -1.5 -0.1 1 -1.5 0.1 1 -1.5" ctrl="-0.1 0.8 -1.5 0.1 0.8 -1.5 -0.1 1.0 -1.5 0.1 1.0 -1.5"/>
  </keyframe>
</mujoco>
