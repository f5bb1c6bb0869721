# PPO hyperparameters per env, rl-baselines3-zoo format (usable with
# `python -m rl_zoo3.train --algo ppo --env <id> --gym-packages surg_envs --conf-file configs/agents/ppo.yml`).
# n_timesteps is the `full` budget; configs/agents/budgets.yml holds the `small` one.
SurgEnvs/TrocarTeleop-v0:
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

SurgEnvs/BeatingHeart-v0:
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

# same as v0 (the v1 changes concern recordings and ECGs, not the default task)
SurgEnvs/BeatingHeart-v1:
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
