<!-- TronA1-W on a flat floor, for the MuJoCo viewer: python -m mujoco.viewer --mjcf robots/trona1w/scene.xml -->
<mujoco model="trona1w scene">
  <include file="trona1w.xml"/>
  <statistic center="0 0 0.5" extent="1.5"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="-130" elevation="-20"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" width="300" height="300" mark="edge" markrgb="0.8 0.8 0.8"/>
    <material name="floor" texture="grid" texrepeat="5 5" texuniform="true" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="7" conaffinity="0"/>
  </worldbody>
</mujoco>
