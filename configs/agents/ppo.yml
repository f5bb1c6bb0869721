# PPO hyperparameters per env, rl-baselines3-zoo format (usable with
# `python -m rl_zoo3.train --algo ppo --env <id> --gym-packages surg_envs --conf-file configs/agents/ppo.yml`).
# n_timesteps is the `full` budget; configs/agents/budgets.yml holds the `small` one.
SurgEnvs/TrocarTeleop-v0: &trocar_teleop
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64])"

# v1 trains with the same hyperparameters
SurgEnvs/TrocarTeleop-v1: *trocar_teleop

SurgEnvs/BeatingHeart-v0: &beating_heart
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[128, 128])"

# CleaningSuction: 438-element features observation (maps included), 7 actions (6 tip twist + pump); episodes of
# up to 7500 steps (150 s at 50 Hz)
SurgEnvs/CleaningSuction-v0: &cleaning_suction
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=[256, 256])"

# v1 changes how recordings and ECGs are read, not the default task: the same hyperparameters
SurgEnvs/BeatingHeart-v1: *beating_heart

# VesselClamping: features observation (default obs_mode); pixels: configs/agents/pixels/ppo.yml
SurgEnvs/VesselClamping-v0: &vessel_clamping
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=[128, 128])"

# v2 (learnable reward, -log(1 + J) per term): the same hyperparameters; README "Learning the heart task".
# Best measured at 200k steps (16 mm / 2.2 deg, not yet heart_feedback's 0.9 mm / 0.6 deg) adds, with
# --env-kwargs: {"action_mode": "twist", "max_linear_velocity": 0.1, "max_angular_velocity": 1.0,
#                "offset_curriculum_episodes": 15}
# Round two (gamma 0.95, linear policy head, action_mode origin_twist, obs_mode relative, gSDE, larger
# log_std_init: docs/results/rl/heart_v2_round2.yml) did not learn better at 30-55k steps; a row may carry
# env_kwargs:/eval_env_kwargs: once a configuration that learns is found.
SurgEnvs/BeatingHeart-v2: *beating_heart
SurgEnvs/BeatingHeart-v3: *beating_heart  # v2 with the harmonic phases from motion (same learning problem without a recording)

# v1 changes the liquid's flow constants, not the task or its spaces: the same hyperparameters
SurgEnvs/CleaningSuction-v1: *cleaning_suction

# v1 (the vessel on the organ, a clamp must hold it): the same hyperparameters
SurgEnvs/VesselClamping-v1: *vessel_clamping
