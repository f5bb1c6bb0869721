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

# v2 (learnable reward, -log(1 + J) per term) with the learnable interface as env kwargs (README "Learning the
# heart task", round three): the tool origin's velocity as the action (0.1 m/s, 1 rad/s), only the relative errors,
# tool twist and phases observed, potential-based shaping gamma Phi(s') - Phi(s) with Phi = -(e / 1 mm + e / 1 deg)
# and the agent's gamma, an early end charged at most 100 steps (1 s) at the runaway distance; a low discount
# (an action acts within ~0.1 s) and 16 envs x 128 steps per update. The agent is evaluated with the same
# interface (the shaping changes the return, not the RMS errors) on default physiology.
SurgEnvs/BeatingHeart-v2: &beating_heart_learnable
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: {norm_obs: true, norm_reward: true, gamma: 0.9}
  n_envs: 16
  n_steps: 128
  batch_size: 512
  n_epochs: 10
  gamma: 0.9
  gae_lambda: 0.9
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch={'pi': [64, 64], 'vf': [128, 128]})"
  env_kwargs: {action_mode: origin_twist, obs_mode: relative, max_linear_velocity: 0.1, max_angular_velocity: 1.0,
               shaping_scales: [1.0, 1.0], shaping_gamma: 0.9, termination_charge_steps: 100}
  # evaluation scores the agent with v2's own reward, as every reference controller is scored (the shaping and the
  # charge cap change only the training reward: the actions are the same), so returns compare across policies
  eval_env_kwargs: {shaping_scales: null, termination_charge_steps: 0}
SurgEnvs/BeatingHeart-v3: *beating_heart_learnable  # v2 with the harmonic phases from motion (same learning problem without a recording)

# v1 changes the liquid's flow constants, not the task or its spaces: the same hyperparameters
SurgEnvs/CleaningSuction-v1: *cleaning_suction

# v1 (the vessel on the organ, a clamp must hold it): the same hyperparameters
SurgEnvs/VesselClamping-v1: *vessel_clamping

# v2 (v1 + the early-termination charge): v1's hyperparameters; for training only the charge is capped at
# 200 steps = 1 / (1 - gamma): a crash still costs more than the discounted cost of the worst continuation forever,
# without a one-step charge of up to ~7e5 (clamping) / ~2.4e6 (suction) that swamps the reward normalisation;
# evaluation scores v2's own reward (the full charge), as the reference controllers are scored
SurgEnvs/CleaningSuction-v2:
  <<: *cleaning_suction
  env_kwargs: {termination_charge_steps: 200}
  eval_env_kwargs: {termination_charge_steps: 0}
SurgEnvs/VesselClamping-v2:
  <<: *vessel_clamping
  env_kwargs: {termination_charge_steps: 200}
  eval_env_kwargs: {termination_charge_steps: 0}
