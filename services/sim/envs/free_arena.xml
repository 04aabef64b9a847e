<mujoco model="free_arena">
  <!-- Free driving: a 12 m x 12 m arena, walls only (they are the arena's edge). -->
  <compiler angle="degree"/>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.7" rgb2="0.2 0.22 0.25" width="64" height="64"/>
    <texture name="tiles" type="2d" builtin="checker" rgb1="0.62 0.62 0.6" rgb2="0.55 0.55 0.53" width="256" height="256"/>
    <material name="floor" texture="tiles" texrepeat="2 2" texuniform="true"/>
    <material name="wall" rgba="0.86 0.84 0.78 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.2 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <geom name="wall_south" type="box" pos="0 -6.05 1.2" size="6.1 0.05 1.2" material="wall"/>
    <geom name="wall_north" type="box" pos="0 6.05 1.2" size="6.1 0.05 1.2" material="wall"/>
    <geom name="wall_east" type="box" pos="6.05 0 1.2" size="0.05 6.0 1.2" material="wall"/>
    <geom name="wall_west" type="box" pos="-6.05 0 1.2" size="0.05 6.0 1.2" material="wall"/>
  </worldbody>
</mujoco>
