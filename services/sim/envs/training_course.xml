<mujoco model="training_course">
  <!-- Mock trials: a U-shaped corridor 3 m wide, x from -1.5 to 12, y from -1.5 to 7.5;
       an inner wall from x = -1.5 to 9 at y in [1.45, 1.55] ... [4.45, 4.55] splits the legs. -->
  <compiler angle="degree"/>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.7" rgb2="0.2 0.22 0.25" width="64" height="64"/>
    <texture name="tiles" type="2d" builtin="checker" rgb1="0.6 0.62 0.64" rgb2="0.52 0.54 0.56" width="256" height="256"/>
    <material name="floor" texture="tiles" texrepeat="2 2" texuniform="true"/>
    <material name="wall" rgba="0.8 0.84 0.86 1"/>
    <material name="desk" rgba="0.3 0.45 0.7 1"/>
    <material name="shelf" rgba="0.7 0.3 0.5 1"/>
    <material name="crate" rgba="0.55 0.4 0.2 1"/>
    <material name="pillar" rgba="0.2 0.2 0.2 1"/>
    <material name="stool" rgba="0.9 0.5 0.1 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.2 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <geom name="wall_south" type="box" pos="5.25 -1.55 1.2" size="6.85 0.05 1.2" material="wall"/>
    <geom name="wall_north" type="box" pos="5.25 7.55 1.2" size="6.85 0.05 1.2" material="wall"/>
    <geom name="wall_east" type="box" pos="12.05 3.0 1.2" size="0.05 4.5 1.2" material="wall"/>
    <geom name="wall_west" type="box" pos="-1.55 3.0 1.2" size="0.05 4.5 1.2" material="wall"/>
    <geom name="wall_inner" type="box" pos="3.75 3.0 1.2" size="5.25 1.5 1.2" material="wall"/>
    <!-- desk against the inner wall of the first leg; front face y = 1.05 -->
    <body name="desk" pos="6.0 1.3 0">
      <geom type="box" pos="0 0 0.73" size="0.5 0.25 0.02" material="desk"/>
      <geom type="box" pos="-0.47 0 0.355" size="0.03 0.23 0.355" material="desk"/>
      <geom type="box" pos="0.47 0 0.355" size="0.03 0.23 0.355" material="desk"/>
    </body>
    <!-- a stool behind the desk's working area (easy to back into) -->
    <body name="stool" pos="6.4 -0.8 0">
      <geom type="cylinder" pos="0 0 0.25" size="0.18 0.25" material="stool"/>
    </body>
    <body name="crate" pos="3.0 -1.1 0">
      <geom type="box" pos="0 0 0.3" size="0.35 0.35 0.3" material="crate"/>
    </body>
    <!-- shelf against the east wall; front face x = 10.75 -->
    <body name="shelf" pos="11.5 4.5 0">
      <geom type="box" pos="0 0 0.8" size="0.5 0.5 0.8" material="shelf"/>
      <geom type="box" pos="-0.5 0 0.8" size="0.25 0.45 0.02" material="shelf"/>
    </body>
    <body name="pillar" pos="9.6 3.0 0">
      <geom type="cylinder" pos="0 0 0.6" size="0.15 0.6" material="pillar"/>
    </body>
    <body name="bin" pos="5.0 7.0 0">
      <geom type="cylinder" pos="0 0 0.3" size="0.2 0.3" material="crate"/>
    </body>
  </worldbody>
</mujoco>
