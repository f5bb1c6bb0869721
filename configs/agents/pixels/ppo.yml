# PPO for SurgEnvs/VesselClamping-v0 from pixels (rl-baselines3-zoo format): SB3's MultiInputPolicy, i.e. its
# NatureCNN on the endoscope image plus an MLP on the non-visual state. Train with
#   surg-envs train --env SurgEnvs/VesselClamping-v0 --algo ppo --config configs/agents/pixels/ppo.yml \
#     --env-kwargs '{"obs_mode": "pixels", "image_size": [84, 84]}'
# normalize is off: VecNormalize would rescale the uint8 image the CNN expects.
SurgEnvs/VesselClamping-v0: &vessel_clamping_pixels
  n_timesteps: !!float 2e6
  policy: 'MultiInputPolicy'
  normalize: false
  n_envs: 4
  n_steps: 512
  batch_size: 128
  n_epochs: 4
  gamma: 0.995
  learning_rate: !!float 2.5e-4
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=[128, 128])"

# v1 (the vessel on the organ, a clamp must hold it): the same hyperparameters and the same --env-kwargs
SurgEnvs/VesselClamping-v1: *vessel_clamping_pixels

# v2 (v1 + the early-termination charge): the same hyperparameters and --env-kwargs; for training only the charge
# is capped at 200 steps = 1 / (1 - gamma) (see ../sac.yml), evaluation on v2's own reward
SurgEnvs/VesselClamping-v2:
  <<: *vessel_clamping_pixels
  env_kwargs: {termination_charge_steps: 200}
  eval_env_kwargs: {termination_charge_steps: 0}
