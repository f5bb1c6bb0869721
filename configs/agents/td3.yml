# TD3 hyperparameters per env, rl-baselines3-zoo format (see ppo.yml). Trocar, clamping and suction rows:
# train_freq 8 / gradient_steps 2 as in sac.yml.
# Trocar (gradient_steps 4, not 2): with the SAC row's schedule TD3's deterministic actor saturated at +-1 within
# 30k steps and every episode ended on the 20 N limit (the env's reward has no crash cost, so crashing fast was a
# local optimum); what made it learn (README "Off-policy update schedules"): the alive bonus at 5 instead of 1 in
# training only (evaluation on the env's reward), broader exploration (noise 0.2) and random actions for the first
# 5,000 steps, a slower actor (lr 3e-4, policy_delay 4), 4 gradient steps every 8 env steps and a 256x256 network.
SurgEnvs/TrocarTeleop-v0: &trocar_teleop
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: true
  env_kwargs:
    reward_weights: {alive: 5.0}
  eval_env_kwargs:
    reward_weights: {alive: 1.0}
  learning_starts: 5000
  buffer_size: 300000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 3e-4
  noise_type: 'normal'
  noise_std: 0.2
  policy_delay: 4
  train_freq: 8
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[256, 256])"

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
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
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
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 8
  gradient_steps: 2
  policy_kwargs: "dict(net_arch=[256, 256])"

# v1 changes how recordings and ECGs are read, not the default task: the same hyperparameters
SurgEnvs/BeatingHeart-v1: *beating_heart

# VesselClamping: features observation (default obs_mode); pixels: configs/agents/pixels/td3.yml
SurgEnvs/VesselClamping-v0: &vessel_clamping
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  normalize: true
  learning_starts: 1000
  buffer_size: 500000
  batch_size: 256
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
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
  learning_rate: !!float 1e-3
  train_freq: 4
  gradient_steps: 4
  noise_type: 'normal'
  noise_std: 0.1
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
SurgEnvs/CleaningSuction-v2:
  <<: *cleaning_suction
  env_kwargs: {termination_charge_steps: 200}
  eval_env_kwargs: {termination_charge_steps: 0}
# VesselClamping-v2: the agent's interface as in sac.yml (fulcrum_twist, 10 mm/s, 0.1 rad/s); TD3's schedule that of
# the trocar rows (random actions for the first 5,000 steps, noise 0.3, a slower actor: lr 3e-4, policy_delay 4,
# 4 gradient steps every 8 env steps, 256x256): with the v1 row's schedule on this interface the deterministic actor
# saturated a rotation and ran into a joint or the lateral limit in 10-13 s (docs/results/rl/
# offpolicy_clamping_suction_v3.md; on CleaningSuction-v2 this recipe trained worse than untrained: not used there)
SurgEnvs/VesselClamping-v2:
  <<: *vessel_clamping
  env_kwargs: {termination_charge_steps: 200, action_mode: fulcrum_twist, max_linear_velocity: 0.01,
               max_angular_velocity: 0.1}
  eval_env_kwargs: {termination_charge_steps: 0}
  learning_starts: 5000
  learning_rate: !!float 3e-4
  noise_std: 0.3
  policy_delay: 4
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[256, 256])"
