# TD3 hyperparameters per env, rl-baselines3-zoo format (see ppo.yml).
SurgEnvs/TrocarTeleop-v0:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[64, 64])"

SurgEnvs/BeatingHeart-v0:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[128, 128])"

# same as v0 (the v1 changes concern recordings and ECGs, not the default task)
SurgEnvs/BeatingHeart-v1:
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[128, 128])"
