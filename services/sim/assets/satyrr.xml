<!--
  A wheeled inverted pendulum in the spirit of SATYRR (two wheels, a torso that
  must be balanced, arms, a head with an RGB-D camera about 0.9 m above ground).

  Frame conventions
  - The free-floating body "chassis" has its origin on the wheel axle, midway
    between the wheels; x forward, y left, z up. At rest it stands at
    z = wheel radius (0.10 m).
  - Wheel hinges turn about +y; positive wheel speed drives the robot forward.
  - Camera "head_cam" is 0.80 m above the axle (0.90 m above ground), tilted
    15 deg down; MuJoCo cameras look along their -z axis.
  - All robot geoms are in geom group 2 so the head camera can leave them out.
-->
<mujoco model="satyrr">
  <compiler angle="degree"/>
  <default>
    <default class="satyrr">
      <geom group="2" contype="1" conaffinity="1" friction="1.0 0.02 0.001"/>
      <joint damping="0.02" armature="0.005"/>
      <motor ctrllimited="true" ctrlrange="-12 12" gear="1"/>
    </default>
  </default>

  <asset>
    <material name="satyrr_shell" rgba="0.85 0.85 0.88 1"/>
    <material name="satyrr_dark" rgba="0.15 0.15 0.18 1"/>
    <material name="satyrr_tyre" rgba="0.05 0.05 0.05 1"/>
  </asset>

  <worldbody>
    <body name="chassis" pos="0 0 0.10" childclass="satyrr">
      <freejoint name="root"/>
      <!-- hip block over the axle and the torso -->
      <geom name="hip" type="box" pos="0 0 0.06" size="0.06 0.17 0.05" mass="2.0"
            material="satyrr_dark"/>
      <geom name="torso" type="box" pos="0 0 0.33" size="0.08 0.14 0.20" mass="8.0"
            material="satyrr_shell"/>
      <geom name="arm_l" type="capsule" fromto="-0.03 0.18 0.50 0.03 0.19 0.28" size="0.03"
            mass="0.6" material="satyrr_dark"/>
      <geom name="arm_r" type="capsule" fromto="-0.03 -0.18 0.50 0.03 -0.19 0.28" size="0.03"
            mass="0.6" material="satyrr_dark"/>
      <geom name="neck" type="cylinder" pos="0 0 0.57" size="0.03 0.03" mass="0.3"
            material="satyrr_dark"/>
      <geom name="head" type="box" pos="0 0 0.69" size="0.07 0.10 0.09" mass="1.5"
            material="satyrr_shell"/>
      <site name="imu" pos="0 0 0.33" size="0.01"/>
      <!-- xyaxes: image x to the robot's right, image up tilted 15 deg back -->
      <camera name="head_cam" pos="0.08 0 0.80" fovy="55"
              xyaxes="0 -1 0 0.2588 0 0.9659"/>
      <body name="wheel_l" pos="0 0.215 0">
        <joint name="wheel_l" type="hinge" axis="0 1 0"/>
        <geom name="wheel_l" type="cylinder" size="0.10 0.025" zaxis="0 1 0" mass="0.8"
              material="satyrr_tyre"/>
      </body>
      <body name="wheel_r" pos="0 -0.215 0">
        <joint name="wheel_r" type="hinge" axis="0 1 0"/>
        <geom name="wheel_r" type="cylinder" size="0.10 0.025" zaxis="0 1 0" mass="0.8"
              material="satyrr_tyre"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="wheel_l" joint="wheel_l" class="satyrr"/>
    <motor name="wheel_r" joint="wheel_r" class="satyrr"/>
  </actuator>
</mujoco>
