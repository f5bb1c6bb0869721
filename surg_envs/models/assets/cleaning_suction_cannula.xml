<!--
  The irrigation/suction cannula of CleaningSuction (issue 13), attached by surg_envs/models/suction.py to the
  instrument's tool_tip body in place of the grasper jaws (frame F_c: z along the shaft into the patient, the tip
  at the origin). A 5 mm tube ending in a rounded nozzle (the only geom that collides with the organ); the
  irrigation channel opens on the shaft axis at the "nozzle" site. Two laser pointers along z_c at y_c = -+4 mm and
  an LED at x_c = 4 mm (Krupa et al., Sec. 2.1, Fig. 4; surg_envs/sensors/laser_features.py: MarkerGeometry).
-->
<mujoco>
  <asset>
    <material name="cannula_steel" rgba="0.8 0.82 0.85 1" reflectance="0"/>
    <material name="cannula_led" rgba="0.2 1.0 0.2 1" emission="1" reflectance="0"/>
  </asset>
  <worldbody>
    <body name="tip">
      <geom name="tube" type="cylinder" fromto="0 0 -0.03 0 0 -0.0025" size="0.0025" material="cannula_steel" contype="0" conaffinity="0"/>
      <geom name="nozzle" type="sphere" pos="0 0 -0.0025" size="0.0025" material="cannula_steel"
            contype="1" conaffinity="0" condim="3"/>
      <geom name="laser_1" type="cylinder" fromto="0 -0.004 -0.012 0 -0.004 -0.002" size="0.0012"
            material="cannula_steel" contype="0" conaffinity="0"/>
      <geom name="laser_2" type="cylinder" fromto="0 0.004 -0.012 0 0.004 -0.002" size="0.0012"
            material="cannula_steel" contype="0" conaffinity="0"/>
      <geom name="led" type="sphere" pos="0.004 0 0" size="0.0012" material="cannula_led" contype="0" conaffinity="0"/>
      <!-- emitters: each casts along its +z (= z_c); surg_envs/sensors/laser_spot.py: LaserSpots -->
      <site name="nozzle" pos="0 0 0" size="0.0005" group="4"/>
      <site name="laser_1" pos="0 -0.004 0" size="0.0005" group="4"/>
      <site name="laser_2" pos="0 0.004 0" size="0.0005" group="4"/>
      <site name="led" pos="0.004 0 0" size="0.0005" group="4"/>
    </body>
  </worldbody>
</mujoco>
