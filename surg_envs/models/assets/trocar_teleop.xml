<!--
  surg-envs: TrocarTeleop scene, composed of the shared trocar-arm parts (trocar_arm/arm.xml: robot, F/T sensor,
  instrument; trocar_arm/port.xml: the trocar chain in the abdominal wall; trocar_arm/abdomen.xml: patient and
  cameras). The order of the includes fixes the compiled model (body and geom ids): keep it.
  Units: metres, kilograms, seconds, radians.
-->
<mujoco model="trocar_teleop">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast">
    <flag contact="disable"/>
  </option>
  <size memory="2M"/>

  <include file="common/visual.xml"/>
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0"/>
    <joint armature="0.05" damping="0"/>
  </default>

  <worldbody>
    <light name="key" pos="0.2 -0.8 2.0" dir="-0.1 0.4 -1" directional="true" castshadow="false" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor"/>

  </worldbody>
  <include file="trocar_arm/abdomen.xml"/>
  <include file="trocar_arm/arm.xml"/>
  <include file="trocar_arm/port.xml"/>
</mujoco>
