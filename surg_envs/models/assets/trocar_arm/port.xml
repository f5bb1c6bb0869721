<!--
  The trocar port: a closed kinematic chain simulated by MuJoCo itself.
    world -> incision (two lateral slide joints, stiffness g and damping: the abdominal wall)
          -> trocar_sleeve (ball joint: the shaft may pivot about the incision point)
          -> trocar_follower (slide joint along the shaft axis: its position is the depth d)
          == weld equality to the instrument's tool_tip frame (arm.xml).
  Any lateral motion of the shaft at the incision drags the incision against the wall spring, and the reaction
  reaches the F/T sensor through the weld: the paper's f = -g x_p (Krupa et al., Eq. 15).
  Wall stiffness, damping, trocar friction and depth are set per episode by surg_envs/models/trocar.py.
-->
<mujoco>
  <asset>
    <material name="trocar" rgba="0.2 0.6 0.9 0.6" reflectance="0"/>
  </asset>
  <worldbody>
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

</mujoco>
