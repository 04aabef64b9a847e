<mujoco model="e1_hallway">
  <!-- E1: L-shaped indoor hallway (2.6 m wide, legs of 33 m and 17 m) with three workstations. -->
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
    <texture name="wood" type="2d" builtin="gradient" rgb1="0.72 0.45 0.2" rgb2="0.45 0.25 0.1" width="64" height="64"/>
    <material name="desk_wood" texture="wood" texuniform="true" texrepeat="3 3"/>
    <material name="desk_wood_top" rgba="0.78 0.52 0.26 1"/>
    <material name="lab_white" rgba="0.9 0.9 0.9 1"/>
    <texture name="lab_check" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.7 0.7 0.72" width="64" height="64"/>
    <material name="lab_top" texture="lab_check" texuniform="true" texrepeat="4 4"/>
    <material name="red_bench" rgba="0.85 0.12 0.1 1"/>
    <texture name="yellow_red" type="2d" builtin="checker" rgb1="0.95 0.8 0.1" rgb2="0.85 0.15 0.1" width="64" height="64"/>
    <material name="red_top" texture="yellow_red" texuniform="true" texrepeat="6 6"/>
    <material name="chair_grey" rgba="0.5 0.5 0.5 1"/>
    <material name="bin_dark" rgba="0.12 0.14 0.2 1"/>
    <material name="plant_pot" rgba="0.35 0.5 0.3 1"/>
    <material name="cooler" rgba="0.55 0.75 0.95 1"/>
    <material name="cabinet" rgba="0.4 0.3 0.22 1"/>
    <texture name="cardboard" type="2d" builtin="checker" rgb1="0.7 0.55 0.35" rgb2="0.62 0.48 0.3" width="32" height="32"/>
    <material name="cardboard" texture="cardboard" texuniform="true" texrepeat="5 5"/>
    <material name="bench_grey" rgba="0.6 0.6 0.58 1"/>
    <material name="post_yellow" rgba="0.95 0.85 0.1 1"/>
    <material name="cart_metal" rgba="0.7 0.72 0.75 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.2 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <geom name="wall_south" type="box" pos="15.7 -1.35 1.2" size="17.3 0.05 1.2" material="wall"/>
    <geom name="wall_north" type="box" pos="14.4 1.35 1.2" size="15.95 0.05 1.2" material="wall"/>
    <geom name="wall_east" type="box" pos="32.95 8.35 1.2" size="0.05 9.75 1.2" material="wall"/>
    <geom name="wall_west_b" type="box" pos="30.25 9.7 1.2" size="0.05 8.35 1.2" material="wall"/>
    <geom name="wall_back" type="box" pos="-1.55 0 1.2" size="0.05 1.4 1.2" material="wall"/>
    <geom name="wall_end" type="box" pos="31.6 18.05 1.2" size="1.35 0.05 1.2" material="wall"/>
    <!-- workstation 1 against the north wall; front face y = 0.70 -->
    <body name="workstation_1" pos="8.5 1 0">
      <geom type="box" pos="0 0 0.73" size="0.6 0.3 0.02" material="desk_wood_top"/>
      <geom type="box" pos="-0.57 0 0.355" size="0.03 0.28 0.355" material="desk_wood"/>
      <geom type="box" pos="0.57 0 0.355" size="0.03 0.28 0.355" material="desk_wood"/>
      <geom type="box" pos="0 0.2 0.95" size="0.25 0.02 0.18" material="bin_dark"/>
    </body>
    <!-- low-contrast chair behind working area 1 (easy to back into) -->
    <body name="chair_1" pos="8.8 -0.75 0">
      <geom type="box" pos="0 0 0.45" size="0.22 0.22 0.03" material="chair_grey"/>
      <geom type="box" pos="0 0.2 0.72" size="0.22 0.02 0.25" material="chair_grey"/>
      <geom type="box" pos="-0.19 -0.19 0.21" size="0.02 0.02 0.21" material="chair_grey"/>
      <geom type="box" pos="-0.19 0.19 0.21" size="0.02 0.02 0.21" material="chair_grey"/>
      <geom type="box" pos="0.19 -0.19 0.21" size="0.02 0.02 0.21" material="chair_grey"/>
      <geom type="box" pos="0.19 0.19 0.21" size="0.02 0.02 0.21" material="chair_grey"/>
    </body>
    <!-- white lab bench against the south wall; front face y = -0.70 -->
    <body name="workstation_2" pos="18.7 -1 0">
      <geom type="box" pos="0 0 0.73" size="0.6 0.3 0.02" material="lab_top"/>
      <geom type="box" pos="-0.57 0 0.355" size="0.03 0.28 0.355" material="lab_white"/>
      <geom type="box" pos="0.57 0 0.355" size="0.03 0.28 0.355" material="lab_white"/>
    </body>
    <!-- dark bin behind working area 2 -->
    <body name="trash_bin" pos="18.9 0.75 0">
      <geom type="cylinder" pos="0 0 0.3" size="0.2 0.3" material="bin_dark"/>
    </body>
    <!-- red/yellow bench against the east wall of leg B; front face x = 32.30 -->
    <body name="workstation_3" pos="32.6 10.8 0">
      <geom type="box" pos="0 0 0.73" size="0.3 0.6 0.02" material="red_top"/>
      <geom type="box" pos="-0.27 0 0.355" size="0.03 0.58 0.355" material="red_bench"/>
      <geom type="box" pos="0.27 0 0.355" size="0.03 0.58 0.355" material="red_bench"/>
    </body>
    <!-- plant pot behind working area 3 -->
    <body name="plant" pos="30.65 11.1 0">
      <geom type="cylinder" pos="0 0 0.25" size="0.25 0.25" material="plant_pot"/>
      <geom type="cylinder" pos="0 0 0.6" size="0.15 0.6" material="plant_pot"/>
    </body>
    <body name="water_cooler" pos="13.6 -1.08 0">
      <geom type="cylinder" pos="0 0 0.55" size="0.17 0.55" material="cooler"/>
    </body>
    <!-- cabinet narrowing the hallway -->
    <body name="cabinet" pos="24.6 1.05 0">
      <geom type="box" pos="0 0 0.6" size="0.4 0.22 0.6" material="cabinet"/>
    </body>
    <body name="boxes" pos="26.9 -1 0">
      <geom type="box" pos="0 0 0.3" size="0.3 0.25 0.3" material="cardboard"/>
      <geom type="box" pos="0.05 0 0.75" size="0.22 0.2 0.15" material="cardboard"/>
    </body>
    <body name="bench" pos="4.25 -1.1 0">
      <geom type="box" pos="0 0 0.22" size="0.6 0.18 0.22" material="bench_grey"/>
    </body>
    <!-- post just after the corner -->
    <body name="corner_post" pos="31 4.3 0">
      <geom type="cylinder" pos="0 0 0.5" size="0.12 0.5" material="post_yellow"/>
    </body>
    <body name="cart" pos="30.8 14.7 0">
      <geom type="box" pos="0 0 0.45" size="0.35 0.25 0.45" material="cart_metal"/>
    </body>
    <!-- second cabinet and a printer stand along the long leg, a bench in leg B -->
    <body name="cabinet_2" pos="11.5 1.05 0">
      <geom type="box" pos="0 0 0.6" size="0.35 0.22 0.6" material="cabinet"/>
    </body>
    <body name="printer" pos="22.0 -1.05 0">
      <geom type="box" pos="0 0 0.45" size="0.3 0.25 0.45" material="bench_grey"/>
    </body>
    <body name="bench_b" pos="32.6 6.5 0">
      <geom type="box" pos="0 0 0.22" size="0.18 0.6 0.22" material="bench_grey"/>
    </body>
  </worldbody>
</mujoco>
