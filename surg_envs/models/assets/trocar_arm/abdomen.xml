<!-- The patient of the trocar scenes: table, abdomen floor with organs, the abdominal wall and the flanks of
     the insufflated cavity; the overview camera and a laparoscope that looks at the tool tip. -->
<mujoco>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.27 0.3" rgb2="0.3 0.32 0.35" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
    <texture name="skin" type="2d" builtin="flat" rgb1="0.93 0.75 0.65" mark="random" markrgb="0.85 0.6 0.5"
             random="0.05" width="128" height="128"/>
    <material name="wall" texture="skin" rgba="1 1 1 0.55" reflectance="0"/>
    <material name="tissue" rgba="0.65 0.2 0.2 1" reflectance="0"/>
    <material name="cavity" texture="skin" rgba="0.8 0.45 0.4 0.35" reflectance="0"/>
    <material name="liver" rgba="0.45 0.12 0.1 1" reflectance="0"/>
  </asset>
  <worldbody>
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

  </worldbody>
</mujoco>
