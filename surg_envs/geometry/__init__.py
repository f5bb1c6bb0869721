"""Pure geometry at the bottom of the suite (NumPy only, no MuJoCo state): SE(3) and quaternion math (``se3``)
and the trocar's remote-centre-of-motion kinematics (``trocar_kinematics``). Envs, patient models and controllers
all stand on it."""
