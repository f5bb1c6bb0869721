# TD3 for SurgEnvs/VesselClamping-v0 from pixels (rl-baselines3-zoo format): SB3's MultiInputPolicy, i.e. its
# NatureCNN on the endoscope image plus an MLP on the non-visual state. Train with
#   surg-envs train --env SurgEnvs/VesselClamping-v0 --algo td3 --config configs/agents/pixels/td3.yml \
#     --env-kwargs '{"obs_mode": "pixels", "image_size": [84, 84]}'
# normalize is off: VecNormalize would rescale the uint8 image the CNN expects.
SurgEnvs/VesselClamping-v0: &vessel_clamping_pixels
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  normalize: false
  learning_starts: 2000
  buffer_size: 50000
  batch_size: 128
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: "dict(net_arch=[128, 128])"

# v1 (the vessel on the organ, a clamp must hold it): the same hyperparameters and the same --env-kwargs
SurgEnvs/VesselClamping-v1: *vessel_clamping_pixels

# v2 (v1 + the early-termination charge): the same hyperparameters and --env-kwargs; for training only the charge
# is capped at 200 steps = 1 / (1 - gamma) (see ../sac.yml), evaluation on v2's own reward
SurgEnvs/VesselClamping-v2:
  <<: *vessel_clamping_pixels
  env_kwargs: {termination_charge_steps: 200}
  eval_env_kwargs: {termination_charge_steps: 0}
