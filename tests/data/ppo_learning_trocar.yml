# PPO for tests/test_agents.py::test_ppo_learns_insertion_tracking_on_trocar (a learning test that must fail
# for an untrained agent and for holding still). Same as configs/agents/ppo.yml's trocar entry except for
# short rollouts (more updates in a 20k-step budget) and a wider initial action distribution.
SurgEnvs/TrocarTeleop-v1:
  n_timesteps: 20000
  policy: 'MlpPolicy'
  normalize: true
  n_envs: 4
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"
