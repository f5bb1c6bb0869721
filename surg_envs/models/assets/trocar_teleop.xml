<!--
  surg-envs: TrocarTeleop model.

  A 6-DOF anthropomorphic arm with a spherical wrist (industrial proportions: 0.45 m upper arm, 0.42 m forearm,
  velocity-controlled joints) carries a 6-axis force/torque sensor at its flange and a rigid 40 cm instrument.
  The instrument passes through an incision in a compliant abdominal wall.

  The trocar is a closed kinematic chain simulated by MuJoCo itself:
    world -> incision (two lateral slide joints, stiffness g and damping: the wall)
          -> trocar_sleeve (ball joint: the shaft may pivot about the incision point)
          -> trocar_follower (slide joint along the shaft axis: the shaft may slide; its position is the depth d)
          == weld equality to the instrument tip frame.
  The shaft can therefore only pivot about the incision point and slide along its own axis. Any lateral motion of
  the shaft at the incision drags the incision against the wall spring, and the reaction reaches the F/T sensor
  through the weld: the paper's f = -g x_p (Krupa et al., Eq. 15) is what this chain behaves like.

  Wall stiffness, damping, trocar friction and depth are set per episode by surg_envs/models/trocar.py.
  Units: metres, kilograms, seconds, radians.
-->
<mujoco model="trocar_teleop">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <size memory="2M"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <texture name="skin" type="2d" builtin="flat" rgb1="0.93 0.75 0.65" mark="random" markrgb="0.85 0.6 0.5"
             random="0.05" width="128" height="128"/>
    <material name="wall" texture="skin" rgba="1 1 1 0.55" reflectance="0"/>
    <material name="tissue" rgba="0.65 0.2 0.2 1" reflectance="0"/>
    <material name="cavity" texture="skin" rgba="0.8 0.45 0.4 0.35" reflectance="0"/>
    <material name="liver" rgba="0.45 0.12 0.1 1" reflectance="0"/>
    <material name="robot" rgba="0.9 0.55 0.1 1" reflectance="0"/>
    <material name="robot_dark" rgba="0.2 0.2 0.22 1" reflectance="0"/>
    <material name="steel" rgba="0.75 0.77 0.8 1" reflectance="0"/>
    <material name="sensor" rgba="0.15 0.35 0.75 1" reflectance="0"/>
    <material name="trocar" rgba="0.2 0.6 0.9 0.6" reflectance="0"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint armature="0.05" damping="0"/>
    <default class="arm_big">
      <joint armature="0.5" limited="true"/>
      <intvelocity kp="6000" kv="160" forcerange="-300 300" ctrlrange="-2.0 2.0"/>
    </default>
    <default class="arm_wrist">
      <joint armature="0.1" limited="true"/>
      <intvelocity kp="2000" kv="30" forcerange="-60 60" ctrlrange="-3.0 3.0"/>
    </default>
  </default>

  <worldbody>
    <light name="key" pos="0.2 -0.8 2.0" dir="-0.1 0.4 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>

    <!-- patient: abdomen below the wall, organs inside -->
    <geom name="table" type="box" pos="0.05 0 0.05" size="0.35 0.3 0.05" material="robot_dark"/>
    <geom name="abdomen_floor" type="box" pos="0.05 0 0.11" size="0.3 0.25 0.01" material="tissue"/>
    <geom name="liver" type="ellipsoid" pos="0.06 0.04 0.14" size="0.12 0.08 0.03" material="liver"/>
    <geom name="bowel" type="capsule" fromto="-0.12 -0.1 0.135 0.2 -0.12 0.135" size="0.02" material="tissue"/>
    <geom name="abdominal_wall" type="box" pos="0.05 0 0.30" size="0.3 0.25 0.006" material="wall"/>
    <!-- flanks of the insufflated cavity, so that the laparoscope sees an enclosed space -->
    <geom name="flank_left" type="box" pos="0.05 0.25 0.205" size="0.3 0.006 0.095" material="cavity"/>
    <geom name="flank_right" type="box" pos="0.05 -0.25 0.205" size="0.3 0.006 0.095" material="cavity"/>
    <geom name="flank_head" type="box" pos="0.35 0 0.205" size="0.006 0.25 0.095" material="cavity"/>
    <geom name="flank_foot" type="box" pos="-0.25 0 0.205" size="0.006 0.25 0.095" material="cavity"/>

    <camera name="overview" pos="0.55 -1.35 0.95" xyaxes="0.926 0.378 0 -0.14 0.343 0.929" fovy="45"/>
    <camera name="laparoscope" pos="0.2 -0.16 0.27" mode="targetbody" target="tool_tip" fovy="70"/>

    <!-- the robot -->
    <body name="arm_base" pos="-0.6 0 0">
      <geom name="pedestal" type="cylinder" fromto="0 0 0 0 0 0.30" size="0.1" material="robot_dark"/>
      <body name="link1" pos="0 0 0.30" gravcomp="1">
        <joint name="j1" class="arm_big" axis="0 0 1" range="-2.79 2.79"/>
        <inertial pos="0 0 0.07" mass="8" diaginertia="0.06 0.06 0.05"/>
        <geom type="cylinder" fromto="0 0 0 0 0 0.15" size="0.085" material="robot"/>
        <body name="link2" pos="0 0 0.15" gravcomp="1">
          <joint name="j2" class="arm_big" axis="0 1 0" range="-2.39 2.39"/>
          <inertial pos="0 0 0.22" mass="6" diaginertia="0.12 0.12 0.01"/>
          <geom type="cylinder" fromto="0 -0.09 0 0 0.09 0" size="0.07" material="robot_dark"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.45" size="0.06" material="robot"/>
          <body name="link3" pos="0 0 0.45" gravcomp="1">
            <joint name="j3" class="arm_big" axis="0 1 0" range="-2.48 2.48"/>
            <inertial pos="0 0 0.1" mass="3" diaginertia="0.02 0.02 0.004"/>
            <geom type="cylinder" fromto="0 -0.07 0 0 0.07 0" size="0.055" material="robot_dark"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.20" size="0.045" material="robot"/>
            <body name="link4" pos="0 0 0.20" gravcomp="1">
              <joint name="j4" class="arm_wrist" axis="0 0 1" range="-4.71 4.71"/>
              <inertial pos="0 0 0.11" mass="1.5" diaginertia="0.007 0.007 0.001"/>
              <geom type="capsule" fromto="0 0 0 0 0 0.22" size="0.038" material="robot"/>
              <body name="link5" pos="0 0 0.22" gravcomp="1">
                <joint name="j5" class="arm_wrist" axis="0 1 0" range="-1.83 2.09"/>
                <inertial pos="0 0 0.03" mass="0.8" diaginertia="0.001 0.001 0.0008"/>
                <geom type="cylinder" fromto="0 -0.045 0 0 0.045 0" size="0.038" material="robot_dark"/>
                <body name="link6" pos="0 0 0.05" gravcomp="1">
                  <joint name="j6" class="arm_wrist" axis="0 0 1" range="-4.71 4.71"/>
                  <inertial pos="0 0 0.015" mass="0.3" diaginertia="0.0003 0.0003 0.0003"/>
                  <geom type="cylinder" fromto="0 0 0 0 0 0.03" size="0.035" material="robot_dark"/>
                  <!-- flange; the instrument is mounted on the F/T sensor -->
                  <body name="instrument" pos="0 0 0.03">
                    <site name="ft_site" pos="0 0 0" size="0.012" rgba="0.1 0.3 0.8 1"/>
                    <inertial pos="0 0 0.06" mass="0.35" diaginertia="0.0012 0.0012 0.0002"/>
                    <geom name="ft_sensor" type="cylinder" fromto="0 0 0 0 0 0.02" size="0.03" material="sensor"/>
                    <geom name="handle" type="box" pos="0 0 0.045" size="0.018 0.025 0.025" material="robot_dark"/>
                    <geom name="shaft" type="capsule" fromto="0 0 0.02 0 0 0.40" size="0.005" material="steel"/>
                    <body name="tool_tip" pos="0 0 0.40">
                      <site name="tool_tip" pos="0 0 0" size="0.006" rgba="0.9 0.9 0.2 1"/>
                      <geom name="jaw_a" type="box" pos="0.003 0 -0.006" size="0.002 0.003 0.008" material="steel"/>
                      <geom name="jaw_b" type="box" pos="-0.003 0 -0.006" size="0.002 0.003 0.008" material="steel"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- the abdominal wall at the incision: lateral spring-damper, pivot, sliding sleeve -->
    <body name="incision" pos="0 0 0.30">
      <joint name="wall_x" type="slide" axis="1 0 0" stiffness="500" damping="5" armature="0"/>
      <joint name="wall_y" type="slide" axis="0 1 0" stiffness="500" damping="5" armature="0"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
      <site name="incision" pos="0 0 0" size="0.008" rgba="0.9 0.1 0.1 1"/>
      <!-- the sleeve frame has its z axis pointing into the patient, like the tool frame F_c -->
      <body name="trocar_sleeve" quat="0 1 0 0" gravcomp="1">
        <joint name="trocar_pivot" type="ball" damping="0.0005" armature="0"/>
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>
        <geom name="cannula" type="cylinder" fromto="0 0 -0.03 0 0 0.03" size="0.009" material="trocar"/>
        <body name="trocar_follower" gravcomp="1">
          <joint name="trocar_depth" type="slide" axis="0 0 1" range="0.005 0.395" armature="0"/>
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-5 1e-5 1e-5"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- the follower frame coincides with the tool-tip frame F_c: identity relative pose -->
    <weld name="trocar_closure" body1="trocar_follower" body2="tool_tip" relpose="0 0 0 1 0 0 0"
          solref="0.004 1" solimp="0.99 0.999 0.0005 0.5 2"/>
  </equality>

  <actuator>
    <intvelocity name="v1" joint="j1" class="arm_big" actrange="-2.79 2.79"/>
    <intvelocity name="v2" joint="j2" class="arm_big" actrange="-2.39 2.39"/>
    <intvelocity name="v3" joint="j3" class="arm_big" actrange="-2.48 2.48"/>
    <intvelocity name="v4" joint="j4" class="arm_wrist" actrange="-4.71 4.71"/>
    <intvelocity name="v5" joint="j5" class="arm_wrist" actrange="-1.83 2.09"/>
    <intvelocity name="v6" joint="j6" class="arm_wrist" actrange="-4.71 4.71"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
  </sensor>
</mujoco>
