# PPO for residual agents (`surg-envs train --algo ppo --residual-on POLICY --config configs/agents/residual/ppo.yml`),
# rl-baselines3-zoo format. The trocar row of configs/agents/ppo.yml with a narrower initial action distribution
# (log_std_init -3: std 0.05 of the residual's [-1, 1] range, so that exploration does not undo the base
# controller's force loop). Used with --residual-scale 0.05 on hybrid_ls; README "RL: residual agents".
SurgEnvs/TrocarTeleop-v1:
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
  policy_kwargs: "dict(log_std_init=-3.0, net_arch=[64, 64])"
