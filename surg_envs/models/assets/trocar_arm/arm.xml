<!--
  The robot of the trocar scenes: a 6-DOF anthropomorphic arm with a spherical wrist (industrial proportions:
  0.45 m upper arm, 0.42 m forearm, velocity-controlled MuJoCo intvelocity joints, link weights compensated),
  a 6-axis force/torque sensor at its flange (MuJoCo force + torque sensors on the site ft_site of the
  instrument body, the child of the flange) and a rigid 40 cm instrument ending in the tool_tip body.
  surg_envs/models/trocar.py looks every joint, actuator and sensor up by name.
-->
<mujoco>
  <asset>
    <material name="robot" rgba="0.9 0.55 0.1 1" reflectance="0"/>
    <material name="robot_dark" rgba="0.2 0.2 0.22 1" reflectance="0"/>
    <material name="steel" rgba="0.75 0.77 0.8 1" reflectance="0"/>
    <material name="sensor" rgba="0.15 0.35 0.75 1" reflectance="0"/>
  </asset>

  <default>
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

  </worldbody>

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
