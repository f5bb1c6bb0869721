# SAC hyperparameters per env, rl-baselines3-zoo format (see ppo.yml). Trocar, clamping and suction rows:
# train_freq 8 / gradient_steps 2, one update of 2 gradient steps every 8 env steps (4x fewer gradient steps than
# SB3's default 1 / 1).
SurgEnvs/TrocarTeleop-v0: &trocar_teleop
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 512
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 2
  # entropy coefficient learnt from 0.01 instead of SB3's 1.0: with rewards of order one per step a start at 1.0
  # keeps the policy near-random for the whole small budget (measured: README "Off-policy update schedules")
  ent_coef: 'auto_0.01'
  policy_kwargs: "dict(net_arch=[64, 64])"

# v1 trains with the same hyperparameters
SurgEnvs/TrocarTeleop-v1: *trocar_teleop

SurgEnvs/BeatingHeart-v0: &beating_heart
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.005
  learning_rate: !!float 3e-4
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[128, 128])"

SurgEnvs/CleaningSuction-v0: &cleaning_suction
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 500000
  batch_size: 256
  gamma: 0.995
  tau: 0.005
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 2
  policy_kwargs: "dict(net_arch=[256, 256])"

# v1 changes how recordings and ECGs are read, not the default task: the same hyperparameters
SurgEnvs/BeatingHeart-v1: *beating_heart

# VesselClamping: features observation (default obs_mode); pixels: configs/agents/pixels/sac.yml
SurgEnvs/VesselClamping-v0: &vessel_clamping
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 500000
  batch_size: 256
  gamma: 0.995
  tau: 0.005
  learning_rate: !!float 3e-4
  train_freq: 8
  gradient_steps: 2
  policy_kwargs: "dict(net_arch=[128, 128])"

# v2 (learnable reward, -log(1 + J) per term) and v3: the agent's interface is the tool origin's velocity
# (origin_twist, 0.1 m/s, 1 rad/s) from the 16 relative-error features; for training only, the termination term's
# weight is 0.01 (a crash costs ~140 instead of ~14,000 on one step, still more than the 0.9-discounted cost of
# staying at the runaway distance, 71); evaluation on the env's own reward. README "Off-policy update schedules".
SurgEnvs/BeatingHeart-v2: &beating_heart_learnable
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: {norm_obs: true, norm_reward: false}
  env_kwargs:
    action_mode: origin_twist
    obs_mode: relative
    max_linear_velocity: 0.1
    max_angular_velocity: 1.0
    reward_weights: {position: -1.0, orientation: -1.0, termination: -0.01}
  eval_env_kwargs:
    reward_weights: {position: -1.0, orientation: -1.0, termination: -1.0}
  learning_starts: 1000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.9
  tau: 0.005
  learning_rate: !!float 1e-3
  train_freq: 4
  gradient_steps: 4
  ent_coef: 'auto_0.01'
  policy_kwargs: "dict(net_arch=[64, 64])"
# v3: v2 with the harmonic phases from motion (the same learning problem without a recording)
SurgEnvs/BeatingHeart-v3: *beating_heart_learnable

# v1 changes the liquid's flow constants, not the task or its spaces: the same hyperparameters
SurgEnvs/CleaningSuction-v1: *cleaning_suction

# v1 (the vessel on the organ, a clamp must hold it): the same hyperparameters
SurgEnvs/VesselClamping-v1: *vessel_clamping

# v2 (v1 + the early-termination charge): v1's hyperparameters; for training only the charge is capped at
# 200 steps = 1 / (1 - gamma): a crash still costs more than the discounted cost of the worst continuation forever,
# without a one-step charge of up to ~7e5 (clamping) / ~2.4e6 (suction) that swamps the reward normalisation;
# evaluation scores v2's own reward (the full charge), as the reference controllers are scored
# v2 (v1 + the early-termination charge): v1's hyperparameters; for training only the charge is capped at
# 200 steps = 1 / (1 - gamma): a crash still costs more than the discounted cost of the worst continuation forever,
# without a one-step charge of up to ~7e5 (clamping) / ~2.4e6 (suction) that swamps the reward normalisation;
# evaluation scores v2's own reward (the full charge), as the reference controllers are scored
# CleaningSuction-v2's SAC row (docs/results/rl/offpolicy_clamping_suction_v3.md, round four): VesselClamping-v2's
# interface and entropy coefficient (below), and for training only a 30 s horizon instead of 300 s, so that the
# 15k-step small budget holds ~10 episodes instead of one (with the 300 s horizon the buffer held no crash to learn
# from); evaluation on the env's 300 s horizon. The time_fraction observation and the termination charge's per-step
# cap follow horizon_s, so they differ between training and evaluation.
SurgEnvs/CleaningSuction-v2:
  <<: *cleaning_suction
  env_kwargs: {termination_charge_steps: 200, action_mode: fulcrum_twist, max_linear_velocity: 0.01,
               max_angular_velocity: 0.1, horizon_s: 30.0}
  eval_env_kwargs: {termination_charge_steps: 0, horizon_s: 300.0}
  ent_coef: 'auto_0.01'
# VesselClamping-v2 also changes the agent's interface (docs/results/rl/offpolicy_clamping_suction_v3.md): with the
# 6-d tip twist every agent episode ended on the 20 N lateral trocar limit within 0.3-16 s (a near-constant lateral
# tip velocity loads the wall); action_mode fulcrum_twist commands (d_dot, omega) about the port inside the Eq. 5
# force loop on the measured lateral force (TrocarArm), scaled to 10 mm/s and 0.1 rad/s (about 2x the visual-servo
# references' saturation); the entropy coefficient learnt from 0.01 (the trocar rows' value). Evaluation uses the
# same interface. (On CleaningSuction-v2 this recipe with the 300 s horizon trained worse than untrained at 15k steps.)
SurgEnvs/VesselClamping-v2:
  <<: *vessel_clamping
  env_kwargs: {termination_charge_steps: 200, action_mode: fulcrum_twist, max_linear_velocity: 0.01,
               max_angular_velocity: 0.1}
  eval_env_kwargs: {termination_charge_steps: 0}
  ent_coef: 'auto_0.01'
