<!--
  surg-envs: CleaningSuction scene (issue 13). The trocar-arm parts of every trocar scene (trocar_arm/arm.xml,
  port.xml, abdomen.xml) plus the organ to clean: a height field (the "organ" hfield, 48 x 48 vertices over a
  11.75 cm square patch centred under the incision; its elevations are written per episode by
  surg_envs/models/suction.py, which also removes the abdomen's ellipsoid liver that the patch replaces and
  attaches the irrigation/suction cannula (cleaning_suction_cannula.xml) in place of the grasper jaws), a fixed
  laparoscope camera "endoscope" looking at the patch, and the liquid/contamination texture drawn on the organ.
  Contacts are on, between the cannula tip (contype 1) and the organ (conaffinity 1) only.
  Units: metres, kilograms, seconds, radians.
-->
<mujoco model="cleaning_suction">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <size memory="4M"/>
  <!-- fixed statistics: the parked spot markers (z = -10 m) must not set the scene extent, hence the clip planes -->
  <statistic center="0 0 0.2" extent="1.0"/>

  <include file="common/visual.xml"/>
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.005"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint armature="0.05" damping="0"/>
  </default>

  <asset>
    <!-- elevations are set per episode; size = (half x, half y, elevation range, base thickness) -->
    <hfield name="organ" nrow="48" ncol="48" size="0.05875 0.05875 0.04 0.01"/>
    <!-- tissue + contamination + liquid colours, one texel per liquid cell, rewritten before each render -->
    <texture name="organ_surface" type="2d" builtin="flat" rgb1="0.62 0.22 0.18" width="48" height="48"/>
    <material name="organ_surface" texture="organ_surface" texrepeat="1 1" specular="0.3" shininess="0.3"
              reflectance="0"/>
    <material name="laser_spot" rgba="0.1 1.0 0.1 1" emission="1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.2 -0.8 2.0" dir="-0.1 0.4 -1" directional="true" castshadow="false"
           diffuse="0.5 0.5 0.5"/>
    <light name="scope_light" pos="0.0 -0.14 0.255" dir="0 0.76 -0.65" castshadow="false" diffuse="0.4 0.4 0.4"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>
    <!-- the organ: soft contact (direct stiffness 400 N/m and damping 10 N s/m per contact, impedance 0.5-0.6 over 5 mm), tissue-like friction -->
    <geom name="organ" type="hfield" hfield="organ" pos="0 0 0.11" material="organ_surface" group="2"
          contype="0" conaffinity="1" condim="3" friction="0.3 0.005 0.0001" solref="-400 -10"
          solimp="0.5 0.6 0.005 0.5 2"/>
    <!-- the laser spots, moved onto the tissue every step by LaserSpots (emissive dots in the image) -->
    <body name="spot_1" mocap="true" pos="0 0 -10"><site name="spot_1" size="0.0012" material="laser_spot"/></body>
    <body name="spot_2" mocap="true" pos="0 0 -10"><site name="spot_2" size="0.0012" material="laser_spot"/></body>
    <!-- fixed laparoscope through a second port, looking at the patch -->
    <camera name="endoscope" pos="0.0 -0.14 0.25" xyaxes="1 0 0 0 0.651 0.759" fovy="50"/>
  </worldbody>

  <include file="trocar_arm/abdomen.xml"/>
  <include file="trocar_arm/arm.xml"/>
  <include file="trocar_arm/port.xml"/>
</mujoco>
