<!--
  surg-envs: VesselClamping scene, composed of the shared trocar-arm parts (trocar_arm/abdomen.xml, arm.xml,
  port.xml) like the TrocarTeleop scene, plus a fixed endoscope camera and the two laser-spot markers.
  surg_envs/models/clamping.py edits the compiled spec with mujoco.MjSpec: it replaces the instrument's tip by a
  clip applier (two jaws on slide joints, MuJoCo position actuators), adds the laser emitters and the LED on the tip,
  replaces the abdomen's ellipsoid liver by a curved organ mesh and lays a compliant vessel (capsules chained by
  hinge joints) on it. Unlike the trocar scene, contacts are on: only the organ, the vessel and the jaws collide
  (contype/conaffinity set there); every other geom keeps contype = conaffinity = 0.
  Geom groups: 0 robot and scene, 1 tissue (what the beams hit), 2 the jaws. Site groups: 0 debugging sites,
  4 optical markers (laser spots, LED; drawn in the endoscope image), 5 emitters (never drawn).
  Units: metres, kilograms, seconds, radians.
-->
<mujoco model="vessel_clamping">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="4M"/>
  <!-- a 1 m scene: znear (relative to the extent) of 3 mm lets the endoscope see tissue a few cm away -->
  <statistic extent="1" center="0 0 0.2"/>

  <include file="common/visual.xml"/>
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.003" zfar="5"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint armature="0.05" damping="0"/>
  </default>

  <asset>
    <material name="laser_spot" rgba="1 0 0 1" emission="1" specular="0" shininess="0" reflectance="0"/>
    <material name="led" rgba="0 1 0 1" emission="1" specular="0" shininess="0" reflectance="0"/>
    <material name="vessel" rgba="0.35 0.08 0.35 1" reflectance="0"/>
    <material name="organ" rgba="0.5 0.16 0.12 1" specular="0.2" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.2 -0.8 2.0" dir="-0.1 0.4 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <light name="endoscope_light" pos="0.12 -0.12 0.27" dir="-0.5 0.5 -0.7" castshadow="false" diffuse="0.4 0.4 0.4"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>
    <!-- the fixed laparoscope; its pose is drawn per episode (surg_envs/envs/vessel_clamping.py) -->
    <camera name="endoscope" pos="0.14 -0.12 0.27" xyaxes="0.65 0.76 0 -0.45 0.38 0.81" fovy="60"/>
    <!-- laser spots: moved to the ray-cast hits every step -->
    <body name="laser_spot_1" mocap="true" pos="0 0 -10">
      <site name="laser_spot_1" type="sphere" size="0.0018" material="laser_spot" group="4"/>
    </body>
    <body name="laser_spot_2" mocap="true" pos="0 0 -10">
      <site name="laser_spot_2" type="sphere" size="0.0018" material="laser_spot" group="4"/>
    </body>
  </worldbody>
  <include file="trocar_arm/abdomen.xml"/>
  <include file="trocar_arm/arm.xml"/>
  <include file="trocar_arm/port.xml"/>
</mujoco>
