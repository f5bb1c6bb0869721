<!-- Shared render settings of every scene: offscreen buffer, no shadow map (shadows are off for image
     observations), the instrument steel. Each scene sets its own headlight and lights. -->
<mujoco>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>
</mujoco>
