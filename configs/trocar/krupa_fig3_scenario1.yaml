# Krupa et al., Fig. 3, first column: true depth d = 0.1 m, initial depth estimate d0 = 0.3 m,
# square-wave omega_x*, omega_y* of +-1.5 deg/s.
env_id: SurgEnvs/TrocarTeleop-v0
env_kwargs:
  depth: 0.1
  stiffness: 500.0          # N/m; see README "Trocar: physical parameters"
  command_profile: square
  command_amplitude: [0.0, 0.026179938779914945, 0.026179938779914945, 0.0]   # (m/s, rad/s x3): 1.5 deg/s
  command_period_s: 10.0
  horizon_s: 20.0
policy_kwargs:
  d0: 0.3
