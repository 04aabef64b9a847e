<mujoco model="e2_warehouse">
  <!-- E2: 46 m warehouse aisle (1.8 m between racks, 1.1-1.3 m past goods) with three target shelves. -->
  <compiler angle="degree"/>
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.7" rgb2="0.2 0.22 0.25" width="64" height="64"/>
    <texture name="concrete" type="2d" builtin="flat" mark="random" random="0.08" rgb1="0.5 0.5 0.5" markrgb="0.38 0.38 0.38" width="256" height="256"/>
    <material name="floor" texture="concrete" texrepeat="4 4" texuniform="true"/>
    <material name="wall" rgba="0.7 0.7 0.68 1"/>
    <texture name="rack" type="2d" builtin="checker" rgb1="0.25 0.35 0.55" rgb2="0.45 0.47 0.5" width="64" height="64"/>
    <material name="rack" texture="rack" texuniform="true" texrepeat="2 2"/>
    <material name="shelf_orange" rgba="0.95 0.45 0.05 1"/>
    <texture name="teal_white" type="2d" builtin="checker" rgb1="0.1 0.6 0.6" rgb2="0.9 0.9 0.9" width="64" height="64"/>
    <material name="shelf_teal" texture="teal_white" texuniform="true" texrepeat="5 5"/>
    <material name="shelf_grey_low" rgba="0.52 0.52 0.5 1"/>
    <material name="pallet" rgba="0.48 0.42 0.35 1"/>
    <texture name="cardboard" type="2d" builtin="checker" rgb1="0.7 0.55 0.35" rgb2="0.62 0.48 0.3" width="32" height="32"/>
    <material name="cardboard" texture="cardboard" texuniform="true" texrepeat="5 5"/>
    <material name="crate_green" rgba="0.2 0.55 0.2 1"/>
    <material name="crate_dark" rgba="0.15 0.15 0.15 1"/>
    <material name="trolley" rgba="0.8 0.75 0.1 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.2 0.3 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor"/>
    <geom name="wall_back" type="box" pos="-1.55 0 1.2" size="0.05 1.6 1.2" material="wall"/>
    <geom name="wall_end" type="box" pos="47.05 0 1.2" size="0.05 1.6 1.2" material="wall"/>
    <geom name="rack_north_0" type="box" pos="0 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_1" type="box" pos="2.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_2" type="box" pos="5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_3" type="box" pos="7.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_5" type="box" pos="12.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_6" type="box" pos="15 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_7" type="box" pos="17.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_8" type="box" pos="20 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_9" type="box" pos="22.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_10" type="box" pos="25 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_11" type="box" pos="27.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_12" type="box" pos="30 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_13" type="box" pos="32.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_14" type="box" pos="35 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_15" type="box" pos="37.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_17" type="box" pos="42.5 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_north_18" type="box" pos="45 1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_0" type="box" pos="0 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_1" type="box" pos="2.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_2" type="box" pos="5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_3" type="box" pos="7.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_4" type="box" pos="10 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_5" type="box" pos="12.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_6" type="box" pos="15 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_7" type="box" pos="17.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_8" type="box" pos="20 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_9" type="box" pos="22.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_11" type="box" pos="27.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_12" type="box" pos="30 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_13" type="box" pos="32.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_14" type="box" pos="35 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_15" type="box" pos="37.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_16" type="box" pos="40 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_17" type="box" pos="42.5 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <geom name="rack_south_18" type="box" pos="45 -1.2 1" size="1.2 0.3 1" material="rack"/>
    <!-- target shelf A (orange goods), face y = 0.90 -->
<body name="shelf_a" pos="10 1.2 0">
      <geom type="box" pos="0 0.27 1" size="1.2 0.03 1" material="rack"/>
      <geom type="box" pos="-1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="0 0 0.05" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 0.6" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.15" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.7" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="-0.5 0 0.3" size="0.35 0.25 0.2" material="shelf_orange"/>
      <geom type="box" pos="0.45 0 0.3" size="0.4 0.25 0.2" material="shelf_orange"/>
      <geom type="box" pos="-0.5 0 0.85" size="0.35 0.25 0.2" material="shelf_orange"/>
      <geom type="box" pos="0.45 0 0.85" size="0.4 0.25 0.2" material="shelf_orange"/>
      <geom type="box" pos="-0.5 0 1.4" size="0.35 0.25 0.2" material="shelf_orange"/>
      <geom type="box" pos="0.45 0 1.4" size="0.4 0.25 0.2" material="shelf_orange"/>
    </body>
    <!-- low-contrast pallet behind working area 1 (face y = -0.30) -->
    <body name="pallet_1" pos="10.4 -0.6 0">
      <geom type="box" pos="0 0 0.07" size="0.5 0.3 0.07" material="pallet"/>
      <geom type="box" pos="0 0 0.45" size="0.45 0.28 0.31" material="pallet"/>
    </body>
    <!-- target shelf B (teal/white goods), face y = -0.90 -->
<body name="shelf_b" pos="25 -1.2 0">
      <geom type="box" pos="0 -0.27 1" size="1.2 0.03 1" material="rack"/>
      <geom type="box" pos="-1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="0 0 0.05" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 0.6" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.15" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.7" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="-0.5 0 0.3" size="0.35 0.25 0.2" material="shelf_teal"/>
      <geom type="box" pos="0.45 0 0.3" size="0.4 0.25 0.2" material="shelf_teal"/>
      <geom type="box" pos="-0.5 0 0.85" size="0.35 0.25 0.2" material="shelf_teal"/>
      <geom type="box" pos="0.45 0 0.85" size="0.4 0.25 0.2" material="shelf_teal"/>
      <geom type="box" pos="-0.5 0 1.4" size="0.35 0.25 0.2" material="shelf_teal"/>
      <geom type="box" pos="0.45 0 1.4" size="0.4 0.25 0.2" material="shelf_teal"/>
    </body>
    <!-- box stack behind working area 2 (face y = 0.20) -->
    <body name="box_stack" pos="24.7 0.55 0">
      <geom type="box" pos="0 0 0.4" size="0.35 0.35 0.4" material="cardboard"/>
    </body>
    <!-- target shelf C (low-contrast grey goods), face y = 0.90 -->
<body name="shelf_c" pos="40 1.2 0">
      <geom type="box" pos="0 0.27 1" size="1.2 0.03 1" material="rack"/>
      <geom type="box" pos="-1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="1.17 0 1" size="0.03 0.3 1" material="rack"/>
      <geom type="box" pos="0 0 0.05" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 0.6" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.15" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="0 0 1.7" size="1.14 0.3 0.025" material="rack"/>
      <geom type="box" pos="-0.5 0 0.3" size="0.35 0.25 0.2" material="shelf_grey_low"/>
      <geom type="box" pos="0.45 0 0.3" size="0.4 0.25 0.2" material="shelf_grey_low"/>
      <geom type="box" pos="-0.5 0 0.85" size="0.35 0.25 0.2" material="shelf_grey_low"/>
      <geom type="box" pos="0.45 0 0.85" size="0.4 0.25 0.2" material="shelf_grey_low"/>
      <geom type="box" pos="-0.5 0 1.4" size="0.35 0.25 0.2" material="shelf_grey_low"/>
      <geom type="box" pos="0.45 0 1.4" size="0.4 0.25 0.2" material="shelf_grey_low"/>
    </body>
    <!-- yellow trolley behind working area 3 (face y = -0.25) -->
    <body name="trolley" pos="39.6 -0.55 0">
      <geom type="box" pos="0 0 0.35" size="0.45 0.3 0.35" material="trolley"/>
      <geom type="box" pos="-0.43 0 0.9" size="0.02 0.28 0.2" material="trolley"/>
    </body>
    <body name="crate_1" pos="2.5 -0.65 0">
      <geom type="box" pos="0 0 0.35" size="0.3 0.25 0.35" material="crate_green"/>
    </body>
    <body name="crate_2" pos="6 0.6 0">
      <geom type="box" pos="0 0 0.3" size="0.3 0.3 0.3" material="crate_dark"/>
    </body>
    <body name="crate_3" pos="13.5 0.6 0">
      <geom type="box" pos="0 0 0.3" size="0.3 0.3 0.3" material="crate_dark"/>
    </body>
    <body name="crate_4" pos="16 -0.6 0">
      <geom type="box" pos="0 0 0.25" size="0.35 0.3 0.25" material="cardboard"/>
    </body>
    <body name="crate_5" pos="19.5 0.62 0">
      <geom type="box" pos="0 0 0.4" size="0.3 0.28 0.4" material="crate_green"/>
    </body>
    <body name="crate_6" pos="21.5 -0.62 0">
      <geom type="box" pos="0 0 0.2" size="0.4 0.28 0.2" material="crate_dark"/>
    </body>
    <body name="crate_7" pos="29 0.6 0">
      <geom type="box" pos="0 0 0.35" size="0.3 0.3 0.35" material="cardboard"/>
    </body>
    <body name="crate_8" pos="31.5 -0.65 0">
      <geom type="box" pos="0 0 0.35" size="0.3 0.25 0.35" material="crate_green"/>
    </body>
    <body name="crate_9" pos="34.5 0.6 0">
      <geom type="box" pos="0 0 0.3" size="0.3 0.3 0.3" material="crate_dark"/>
    </body>
    <body name="crate_10" pos="36.5 -0.6 0">
      <geom type="box" pos="0 0 0.25" size="0.35 0.3 0.25" material="cardboard"/>
    </body>
    <body name="crate_11" pos="43.5 -0.62 0">
      <geom type="box" pos="0 0 0.2" size="0.4 0.28 0.2" material="crate_dark"/>
    </body>
  </worldbody>
</mujoco>
