<!--
  surg-envs: BeatingHeart model.

  The area of interest on the heart surface is the frame of the mocap body "heart" (z axis: outward surface
  normal); its motion is prescribed every control step from surg_envs/physiology/heart_motion.py (or a
  recording). The tool is an ideal rigid body on a free joint whose commanded input is its spatial acceleration
  (Duindam & Sastry, Eq. 20): the env applies the generalised force that produces it. Gravity is off (an ideal,
  gravity-compensated robot). The tool tip collides with the heart; a contact ends the episode.
  Units: metres, kilograms, seconds.
-->
<mujoco model="beating_heart">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 0"/>
  <size memory="1M"/>

  <include file="common/visual.xml"/>
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="epicardium" type="2d" builtin="checker" rgb1="0.72 0.18 0.18" rgb2="0.55 0.1 0.12"
             mark="random" markrgb="0.9 0.75 0.6" random="0.02" width="256" height="256"/>
    <material name="heart" texture="epicardium" texrepeat="6 6" reflectance="0"/>
    <material name="patch" rgba="0.85 0.35 0.3 1" reflectance="0"/>
    <material name="marker" rgba="0.1 0.8 0.2 1" reflectance="0"/>
    <material name="vessel" rgba="0.5 0.1 0.4 1" reflectance="0"/>
    <material name="steel" rgba="0.75 0.77 0.8 1" reflectance="0"/>
    <material name="table" rgba="0.2 0.22 0.25 1" reflectance="0"/>
  </asset>

  <default>
    <geom contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <light name="key" pos="0.3 -0.3 0.8" dir="-0.3 0.3 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" pos="0 0 0" size="0.5 0.5 0.02" material="table"/>
    <camera name="overview" pos="0.14 -0.16 0.2" mode="targetbody" target="heart" fovy="45"/>

    <!-- the area of interest: origin on the surface, z along the outward normal -->
    <body name="heart" mocap="true" pos="0 0 0.1">
      <geom name="myocardium" type="ellipsoid" pos="0 0 -0.035" size="0.06 0.05 0.035" material="heart"
            contype="1" conaffinity="2"/>
      <geom name="patch" type="cylinder" pos="0 0 -0.001" size="0.012 0.001" material="patch"/>
      <geom name="artery" type="capsule" fromto="-0.03 -0.006 0.0002 0.03 0.006 0.0002" size="0.0012" material="vessel"/>
      <geom name="marker_x" type="sphere" pos="0.008 0 0.0005" size="0.0015" material="marker"/>
      <geom name="marker_y" type="sphere" pos="0 0.008 0.0005" size="0.0015" rgba="0.1 0.3 0.9 1"/>
      <site name="heart" pos="0 0 0" size="0.002" rgba="1 1 0 1"/>
    </body>

    <!-- the tool: frame Psi_r at the tip, shaft along +z; at the goal its z axis is the surface normal -->
    <body name="tool" pos="0 0 0.12">
      <freejoint name="tool"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.002 0.002 0.0005"/>
      <geom name="tool_tip" type="sphere" pos="0 0 0" size="0.002" material="steel" contype="2" conaffinity="1"/>
      <geom name="tool_shaft" type="capsule" fromto="0 0 0.003 0 0 0.12" size="0.003" material="steel"/>
      <geom name="tool_jaw" type="box" pos="0.004 0 0.006" size="0.002 0.0015 0.004" material="steel"/>
      <site name="tool" pos="0 0 0" size="0.002"/>
      <!-- looks along -z of the tool frame, towards the heart (Fig. 4b) -->
      <camera name="tool_view" pos="0 0 0.004" quat="1 0 0 0" fovy="60"/>
    </body>
  </worldbody>
</mujoco>
