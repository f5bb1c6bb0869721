"""Pure geometry helpers (no MuJoCo state): trocar kinematics, rotations."""
